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
      <!-- Reliability timing for a 0.2 s MPC control period (README, Reliability): a lost sample
           is noticed at the writer's next heartbeat, so heartbeat every 10 ms while data is
           unacknowledged (never backing off past 20 ms), NACK and repeat NACKs quickly. At 20 %
           packet loss this keeps MPC replies within the period (bench/mpc_loss_sweep.sh); with
           Cyclone's defaults (100 ms, backing off to 8 s; NACK re-sent after 3 s) 15 % were late.
           Heartbeats flow only while a writer has unacknowledged data: idle cost is nil. -->
      <HeartbeatInterval min="5ms" minsched="5ms" max="20ms">10ms</HeartbeatInterval>
      <NackDelay>5ms</NackDelay>
      <AutoReschedNackDelay>50ms</AutoReschedNackDelay>
      <AckDelay>5ms</AckDelay>
    </Internal>
  </Domain>
</CycloneDDS>
