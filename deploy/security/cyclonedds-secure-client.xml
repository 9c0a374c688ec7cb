<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS 0.10 with DDS Security, for a client (qtraj plan / mpc / status, a vehicle, a ground station): loopback only, as
     deploy/cyclonedds-loopback.xml (127.0.0.1, no multicast), plus authentication, access control
     and encryption with the builtin plugins (Debian package libddsc0debian).
     Environment (expanded by Cyclone when the file is read):
       QTRAJ_PKI        the directory made by deploy/security/qtraj-pki.sh (default /etc/qtraj/pki)
       QTRAJ_IDENTITY   the identity under $QTRAJ_PKI/identities/ to use (required)
       QTRAJ_DDS_SECURITY_LIBDIR  where the plugins are (default: Debian amd64's; on arm64
                        /usr/lib/aarch64-linux-gnu/libddsc0debian; see dpkg -L libddsc0debian)
     Use:  QTRAJ_IDENTITY=NAME CYCLONEDDS_URI=file://$PWD/deploy/security/cyclonedds-secure-client.xml ...
     On a LAN, replace the General and Discovery sections by those of deploy/cyclonedds-lan.xml. -->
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
    <Security>
      <Authentication>
        <Library path="${QTRAJ_DDS_SECURITY_LIBDIR:-/usr/lib/x86_64-linux-gnu/libddsc0debian}/libdds_security_auth.so"
                 initFunction="init_authentication" finalizeFunction="finalize_authentication"/>
        <IdentityCA>file:${QTRAJ_PKI:-/etc/qtraj/pki}/ca/ca.pem</IdentityCA>
        <IdentityCertificate>file:${QTRAJ_PKI:-/etc/qtraj/pki}/identities/${QTRAJ_IDENTITY}/cert.pem</IdentityCertificate>
        <PrivateKey>file:${QTRAJ_PKI:-/etc/qtraj/pki}/identities/${QTRAJ_IDENTITY}/key.pem</PrivateKey>
      </Authentication>
      <AccessControl>
        <Library path="${QTRAJ_DDS_SECURITY_LIBDIR:-/usr/lib/x86_64-linux-gnu/libddsc0debian}/libdds_security_ac.so"
                 initFunction="init_access_control" finalizeFunction="finalize_access_control"/>
        <PermissionsCA>file:${QTRAJ_PKI:-/etc/qtraj/pki}/ca/ca.pem</PermissionsCA>
        <Governance>file:${QTRAJ_PKI:-/etc/qtraj/pki}/governance.p7s</Governance>
        <Permissions>file:${QTRAJ_PKI:-/etc/qtraj/pki}/identities/${QTRAJ_IDENTITY}/permissions.p7s</Permissions>
      </AccessControl>
      <Cryptographic>
        <Library path="${QTRAJ_DDS_SECURITY_LIBDIR:-/usr/lib/x86_64-linux-gnu/libddsc0debian}/libdds_security_crypto.so"
                 initFunction="init_crypto" finalizeFunction="finalize_crypto"/>
      </Cryptographic>
    </Security>
  </Domain>
</CycloneDDS>
