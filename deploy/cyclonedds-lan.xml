<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS 0.10 configuration for a deployment on one LAN (qtraj-server on the ground
     station or a compute box, vehicles and operators on the same network); docs/deployment.md.
     Installed as /etc/qtraj/cyclonedds-lan.xml (cmake install), named by qtraj-server.conf's
     cyclonedds-config key; clients take it with the option cyclonedds-config or CYCLONEDDS_URI.
     Tests and demos use cyclonedds-loopback.xml instead and never leave 127.0.0.1.

     The interface is NAMED, never guessed: with autodetermination Cyclone takes the first
     non-loopback interface it likes (on a host with docker0 or a VPN often the wrong one, and
     then every client finds nothing). Set it here, or leave the element as it is and set the
     environment variable QTRAJ_DDS_INTERFACE (the systemd unit reads /etc/qtraj/qtraj.env);
     unset, it is eth0. A name that does not exist stops the participant with the log line
     "NAME: does not match an available interface". An address works too: address="192.168.1.10".
     qtraj-server logs the interfaces it bound at start ("dds selected interfaces: ..."). -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces>
        <!-- The LAN interface by name (attribute name; or address="..." for its IPv4 address).
             autodetermine="true" instead of a name lets Cyclone pick: avoid it on hosts with
             more than one interface. -->
        <NetworkInterface name="${QTRAJ_DDS_INTERFACE:-eth0}"/>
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
      <!-- Without multicast (a network that drops it, Wi-Fi access points, another subnet):
           set AllowMulticast to false above and list every host of the domain as a Peer (its
           address or host name; this host included, so that two processes on it find each
           other). Discovery is then unicast SPDP to every port a peer's participants may use,
           peers x (MaxAutoParticipantIndex + 1) addresses, about 0.4 packets/s each: lower
           MaxAutoParticipantIndex to the processes a host runs at most (e.g. 9). Measured for one
           idle server and 4 peers: 14 packets/s with 9, 320 packets/s with 200, against 2.4 with
           multicast (docs/deployment.md, section 7).
      <Peers>
        <Peer address="192.168.1.20"/>
        <Peer address="192.168.1.21"/>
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
