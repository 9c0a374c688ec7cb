#include "idl/qtraj_dds.hpp"

namespace qtraj::dds {

DdsError::DdsError(const std::string& call, dds_return_t rc)
    : std::runtime_error(call + ": " + dds_strretcode(rc)), code(rc) {}

dds_return_t check(dds_return_t rc, const char* call) {
  if (rc < 0) throw DdsError(call, rc);
  return rc;
}

void set_request_reply_qos(dds_qos_t* q) {
  dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, DDS_SECS(1));
  dds_qset_history(q, DDS_HISTORY_KEEP_ALL, 0);
  dds_qset_durability(q, DDS_DURABILITY_VOLATILE);
}

void set_feedback_qos(dds_qos_t* q) {
  dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, DDS_MSECS(100));
  dds_qset_history(q, DDS_HISTORY_KEEP_LAST, 8);
  dds_qset_durability(q, DDS_DURABILITY_VOLATILE);
}

void set_status_qos(dds_qos_t* q) {
  dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, DDS_SECS(1));
  dds_qset_history(q, DDS_HISTORY_KEEP_LAST, 1);
  dds_qset_durability(q, DDS_DURABILITY_TRANSIENT_LOCAL);
}

Entity make_participant(int domain) {
  const dds_domainid_t id = domain < 0 ? DDS_DOMAIN_DEFAULT : static_cast<dds_domainid_t>(domain);
  return Entity(dds_create_participant(id, nullptr, nullptr), "dds_create_participant");
}

Topics::Topics(dds_entity_t pp) {
  namespace t = topic_names;
  auto make = [pp](const dds_topic_descriptor_t* d, const char* name) {
    return Entity(dds_create_topic(pp, d, name, nullptr, nullptr), "dds_create_topic");
  };
  plan_request = make(&qtraj_msg_dds__PlanRequest__desc, t::kPlanRequest);
  plan_feedback = make(&qtraj_msg_dds__PlanFeedback__desc, t::kPlanFeedback);
  plan_cancel = make(&qtraj_msg_dds__CancelRequest__desc, t::kPlanCancel);
  plan_reply = make(&qtraj_msg_dds__PlanReply__desc, t::kPlanReply);
  mpc_open = make(&qtraj_msg_dds__MpcOpenRequest__desc, t::kMpcOpen);
  mpc_request = make(&qtraj_msg_dds__MpcRequest__desc, t::kMpcRequest);
  mpc_reply = make(&qtraj_msg_dds__MpcReply__desc, t::kMpcReply);
  server_status = make(&qtraj_msg_dds__ServerStatus__desc, t::kServerStatus);
}

namespace {
void set_qos(dds_qos_t* q, QosKind kind) {
  switch (kind) {
    case QosKind::kRequestReply: set_request_reply_qos(q); break;
    case QosKind::kFeedback: set_feedback_qos(q); break;
    case QosKind::kStatus: set_status_qos(q); break;
  }
}
}  // namespace

std::string partition_name_error(const std::string& name) {
  if (name.empty()) return "a partition name may not be empty (no --partition: the default partition)";
  if (name.size() > kMaxPartitionName)
    return "partition '" + name.substr(0, kMaxPartitionName) + "...': longer than " +
           std::to_string(kMaxPartitionName) + " characters";
  for (unsigned char c : name) {
    if (c < 0x21 || c > 0x7e)
      return "partition '" + name + "': only printable ASCII characters, no spaces";
    if (std::strchr("*?[]\\,", c))
      return "partition '" + name + "': may not contain " + std::string(1, static_cast<char>(c)) +
             " (DDS wildcards * ? [ ] \\ and the list separator , are not allowed: a partition is an exact name)";
  }
  return "";
}

namespace {
Entity make_group(dds_entity_t pp, const std::string& partition, bool publisher) {
  if (partition.empty()) return Entity();
  if (std::string e = partition_name_error(partition); !e.empty()) throw std::invalid_argument(e);
  Qos q;
  dds_qset_partition1(q.get(), partition.c_str());
  return publisher ? Entity(dds_create_publisher(pp, q.get(), nullptr), "dds_create_publisher")
                   : Entity(dds_create_subscriber(pp, q.get(), nullptr), "dds_create_subscriber");
}
}  // namespace

Entity make_publisher(dds_entity_t pp, const std::string& partition) { return make_group(pp, partition, true); }
Entity make_subscriber(dds_entity_t pp, const std::string& partition) { return make_group(pp, partition, false); }

Entity make_writer(dds_entity_t pp, dds_entity_t topic, QosKind kind) {
  Qos q;
  set_qos(q.get(), kind);
  return Entity(dds_create_writer(pp, topic, q.get(), nullptr), "dds_create_writer");
}

Entity make_reader(dds_entity_t pp, dds_entity_t topic, QosKind kind) {
  Qos q;
  set_qos(q.get(), kind);
  return Entity(dds_create_reader(pp, topic, q.get(), nullptr), "dds_create_reader");
}

bool publisher_participant(dds_entity_t reader, dds_instance_handle_t publication, dds_guid_t* out) {
  dds_builtintopic_endpoint_t* ep = dds_get_matched_publication_data(reader, publication);
  if (!ep) return false;
  *out = ep->participant_key;
  dds_builtintopic_free_endpoint(ep);
  return true;
}

namespace {
template <class GetHandles, class GetData>
bool matched_participant(dds_entity_t e, const dds_guid_t& participant, GetHandles get_handles,
                         GetData get_data) {
  dds_instance_handle_t handles[64];
  const dds_return_t n = get_handles(e, handles, 64);
  if (n < 0) return false;
  const int count = n < 64 ? static_cast<int>(n) : 64;
  for (int i = 0; i < count; ++i) {
    dds_builtintopic_endpoint_t* ep = get_data(e, handles[i]);
    if (!ep) continue;
    const bool same = same_guid(ep->participant_key, participant);
    dds_builtintopic_free_endpoint(ep);
    if (same) return true;
  }
  if (n > 64) {  // more matches than fit: look at all of them
    std::vector<dds_instance_handle_t> all(static_cast<size_t>(n) + 16);
    const dds_return_t m = get_handles(e, all.data(), all.size());
    for (dds_return_t i = 0; i < m && i < static_cast<dds_return_t>(all.size()); ++i) {
      dds_builtintopic_endpoint_t* ep = get_data(e, all[static_cast<size_t>(i)]);
      if (!ep) continue;
      const bool same = same_guid(ep->participant_key, participant);
      dds_builtintopic_free_endpoint(ep);
      if (same) return true;
    }
  }
  return false;
}
}  // namespace

bool writer_matched_participant(dds_entity_t writer, const dds_guid_t& participant) {
  return matched_participant(writer, participant, dds_get_matched_subscriptions,
                             dds_get_matched_subscription_data);
}

bool reader_matched_participant(dds_entity_t reader, const dds_guid_t& participant) {
  return matched_participant(reader, participant, dds_get_matched_publications,
                             dds_get_matched_publication_data);
}

void write_checked(dds_entity_t writer, const void* sample, const char* what, int attempts) {
  for (int i = 0;; ++i) {
    const dds_return_t rc = dds_write(writer, sample);
    if (rc == DDS_RETCODE_OK) return;
    if (rc != DDS_RETCODE_TIMEOUT || i + 1 >= attempts) throw DdsError(what, rc);
  }
}

}  // namespace qtraj::dds
