<?xml version="1.0" encoding="UTF-8"?>
<!-- Loopback-only Cyclone DDS configuration: the default for tests, benchmarks, demos and CI.
     Nothing leaves 127.0.0.1: one interface, no multicast, the only peer is this machine. -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces>
        <NetworkInterface address="127.0.0.1"/>
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
      <MaxMessageSize>65500B</MaxMessageSize>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>120</MaxAutoParticipantIndex>
      <Peers>
        <Peer address="127.0.0.1"/>
      </Peers>
      <LeaseDuration>2s</LeaseDuration>
    </Discovery>
    <Internal>
      <!-- Above the server's payload limits (idl/qtraj_dds.hpp; checked by tests/contract). -->
      <MaxSampleSize>16MB</MaxSampleSize>
    </Internal>
  </Domain>
</CycloneDDS>
