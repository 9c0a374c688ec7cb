<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS configuration for a real deployment on one LAN (qtraj-server on the ground
     station or a compute box, vehicles and operators on the same network).
     Use it with  CYCLONEDDS_URI=file:///etc/qtraj/cyclonedds-lan.xml  or
     qtraj-server --cyclonedds-config /etc/qtraj/cyclonedds-lan.xml.
     Set the interface to the LAN's (name or address); tests and demos use
     cyclonedds-loopback.xml instead and never leave 127.0.0.1. -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces>
        <!-- The LAN interface; "auto" picks the first non-loopback one. -->
        <NetworkInterface autodetermine="true" priority="default" multicast="default"/>
      </Interfaces>
      <!-- Multicast for discovery only (SPDP); data goes unicast, which behaves better on Wi-Fi. -->
      <AllowMulticast>spdp</AllowMulticast>
      <MaxMessageSize>65500B</MaxMessageSize>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>200</MaxAutoParticipantIndex>
      <!-- A killed server is noticed after this lease (clients then retry elsewhere). -->
      <LeaseDuration>3s</LeaseDuration>
      <!-- Peers outside multicast reach (another subnet): list them here.
      <Peers>
        <Peer address="192.168.1.20"/>
      </Peers>
      -->
    </Discovery>
    <Internal>
      <!-- Bounds every sample. The payloads are unbounded in the IDL, their limits enforced by
           the server (idl/qtraj_dds.hpp): tasks 4 MiB (the client sends up to 12 MiB so that the
           server can answer INVALID_REQUEST), trajectories 8 MiB. Keep this above 12 MiB plus a
           margin; tests/contract/check_contract.py checks it. -->
      <MaxSampleSize>16MB</MaxSampleSize>
      <!-- Reliability timing for a 0.2 s MPC control period (README, Reliability; measured on
           loopback with iptables drops, the same recovery path as on a lossy Wi-Fi link): a lost sample
           is noticed at the writer's next heartbeat, so heartbeat every 10 ms while data is
           unacknowledged (never backing off past 20 ms), NACK and repeat NACKs quickly. At 20 %
           packet loss this keeps MPC replies within the period (bench/mpc_loss_sweep.sh); with
           Cyclone's defaults (100 ms, backing off to 8 s; NACK re-sent after 3 s) 15 % were late.
           Heartbeats flow only while a writer has unacknowledged data: idle cost is nil. -->
      <HeartbeatInterval min="5ms" minsched="5ms" max="20ms">10ms</HeartbeatInterval>
      <NackDelay>5ms</NackDelay>
      <AutoReschedNackDelay>50ms</AutoReschedNackDelay>
      <AckDelay>5ms</AckDelay>
      <!-- Room for bursts of replies without dds_write blocking (checked by the server). -->
      <Watermarks>
        <WhcHigh>2MB</WhcHigh>
      </Watermarks>
    </Internal>
  </Domain>
</CycloneDDS>
