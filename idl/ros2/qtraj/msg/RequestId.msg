# The stable identity of a request (idl/qtraj.idl, RequestId_): the client object's random
# 64-bit id and a per-client sequence number. A retry reuses the id.
uint64 client_id
int64 sequence_number
