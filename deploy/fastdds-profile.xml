<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS 2.9 profile for talking to qtraj over loopback (docs/service.md, "The contract"):
     the QoS of every qtraj topic exactly as qtraj-server and qtraj::Client set them
     (idl/qtraj_dds.cpp: set_request_reply_qos, set_feedback_qos, set_status_qos), and a UDPv4
     transport on 127.0.0.1 only: no builtin transports (no shared memory), no multicast.

       topic                    writer  reliability (max blocking)  history      durability
       rt/qtraj/plan_request    client  RELIABLE (1 s)              KEEP_ALL     VOLATILE
       rt/qtraj/plan_feedback   server  RELIABLE (100 ms)           KEEP_LAST 8  VOLATILE
       rt/qtraj/plan_cancel     client  RELIABLE (1 s)              KEEP_ALL     VOLATILE
       rt/qtraj/plan_reply      server  RELIABLE (1 s)              KEEP_ALL     VOLATILE
       rt/qtraj/mpc_open        client  RELIABLE (1 s)              KEEP_ALL     VOLATILE
       rt/qtraj/mpc_request     client  RELIABLE (1 s)              KEEP_ALL     VOLATILE
       rt/qtraj/mpc_reply       server  RELIABLE (1 s)              KEEP_ALL     VOLATILE
       rt/qtraj/server_status   server  RELIABLE (1 s)              KEEP_LAST 1  TRANSIENT_LOCAL
     Every topic is in the default partition; liveliness, deadline, ownership are DDS defaults.

     Use: FASTRTPS_DEFAULT_PROFILES_FILE=deploy/fastdds-profile.xml (the participant profile and
     the request/reply data_writer and data_reader profiles are the defaults), and for each
     topic create_datawriter_with_profile / create_datareader_with_profile with the topic's name
     as profile name (as rmw_fastrtps does), e.g. "rt/qtraj/server_status"; the topic profiles of
     the same names carry the history for create_topic_with_profile.

     Not QoS on the wire: the large-payload topics (task_json up to 4 MiB, trajectory_json up
     to 8 MiB) use DYNAMIC_REUSABLE history memory (a payload sized for each sample, not for the
     type's bound) and asynchronous publication, and data sharing is off everywhere. Their
     writers also send no piggybacked heartbeats and are paced (256 KiB per 10 ms, 25 MiB/s):
     Fast DDS sends 64 KiB fragments and by default a heartbeat after every socket buffer's
     worth (about 208 KiB), and a Cyclone 0.10 reader that got a heartbeat in the middle of a
     fragmented sample acknowledged it early and never delivered it, so without these a request above
     two fragments (about 130 KB) was lost without an answer; unpaced, a 4 MiB burst overflows
     the receiver's socket buffer and the repair hits the same problem
     (tests/interop/fastdds checks a 4 MiB + 1 task through it). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>qtraj_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
        <maxMessageSize>65500</maxMessageSize>
        <!-- Initial peers are tried for this many participant ids per address (Cyclone's
             loopback configuration allows up to 120 participants; qtraj tests use a few). -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="qtraj_participant" is_default_profile="true">
      <rtps>
        <name>qtraj_fastdds_client</name>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>qtraj_udp_loopback</transport_id>
        </userTransports>
        <defaultUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </defaultUnicastLocatorList>
        <builtin>
          <discovery_config>
            <!-- As Cyclone's loopback configuration: a dead peer is noticed after 2 s. Fast DDS
                 refuses a participant whose lease is shorter than its announcement period
                 (default 3 s): announce every 0.5 s, four times per lease. -->
            <leaseDuration><sec>2</sec></leaseDuration>
            <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
          </discovery_config>
          <!-- Unicast metatraffic only and no multicast list: no multicast at all. -->
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>

    <!-- Defaults: the request/reply QoS (six of the eight topics). -->
    <data_writer profile_name="qtraj_request_reply_writer" is_default_profile="true">
      <topic><historyQos><kind>KEEP_ALL</kind></historyQos></topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>1</sec></max_blocking_time></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
    </data_writer>
    <data_reader profile_name="qtraj_request_reply_reader" is_default_profile="true">
      <topic><historyQos><kind>KEEP_ALL</kind></historyQos></topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>1</sec></max_blocking_time></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
    </data_reader>

    <!-- rt/qtraj/plan_request (PlanRequest_): written by the client, read by the server. -->
    <topic profile_name="rt/qtraj/plan_request"><historyQos><kind>KEEP_ALL</kind></historyQos></topic>
    <data_writer profile_name="rt/qtraj/plan_request">
      <topic><historyQos><kind>KEEP_ALL</kind></historyQos></topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>1</sec></max_blocking_time></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <data_sharing><kind>OFF</kind></data_sharing>
        <publishMode><kind>ASYNCHRONOUS</kind></publishMode>
        <disable_heartbeat_piggyback>true</disable_heartbeat_piggyback>
      </qos>
      <throughputController><bytesPerPeriod>262144</bytesPerPeriod><periodMillisecs>10</periodMillisecs></throughputController>
      <historyMemoryPolicy>DYNAMIC_REUSABLE</historyMemoryPolicy>
    </data_writer>
    <data_reader profile_name="rt/qtraj/plan_request">
      <topic><historyQos><kind>KEEP_ALL</kind></historyQos></topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>1</sec></max_blocking_time></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
      <historyMemoryPolicy>DYNAMIC_REUSABLE</historyMemoryPolicy>
    </data_reader>

    <!-- rt/qtraj/plan_feedback (PlanFeedback_): written by the server, read by the client. -->
    <topic profile_name="rt/qtraj/plan_feedback"><historyQos><kind>KEEP_LAST</kind><depth>8</depth></historyQos></topic>
    <data_writer profile_name="rt/qtraj/plan_feedback">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>8</depth></historyQos></topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>0</sec><nanosec>100000000</nanosec></max_blocking_time></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
    </data_writer>
    <data_reader profile_name="rt/qtraj/plan_feedback">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>8</depth></historyQos></topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>0</sec><nanosec>100000000</nanosec></max_blocking_time></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
    </data_reader>

    <!-- rt/qtraj/plan_cancel (CancelRequest_): written by the client, read by the server. -->
    <topic profile_name="rt/qtraj/plan_cancel"><historyQos><kind>KEEP_ALL</kind></historyQos></topic>
    <data_writer profile_name="rt/qtraj/plan_cancel">
      <topic><historyQos><kind>KEEP_ALL</kind></historyQos></topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>1</sec></max_blocking_time></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
    </data_writer>
    <data_reader profile_name="rt/qtraj/plan_cancel">
      <topic><historyQos><kind>KEEP_ALL</kind></historyQos></topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>1</sec></max_blocking_time></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
    </data_reader>

    <!-- rt/qtraj/plan_reply (PlanReply_): written by the server, read by the client. -->
    <topic profile_name="rt/qtraj/plan_reply"><historyQos><kind>KEEP_ALL</kind></historyQos></topic>
    <data_writer profile_name="rt/qtraj/plan_reply">
      <topic><historyQos><kind>KEEP_ALL</kind></historyQos></topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>1</sec></max_blocking_time></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <data_sharing><kind>OFF</kind></data_sharing>
        <publishMode><kind>ASYNCHRONOUS</kind></publishMode>
        <disable_heartbeat_piggyback>true</disable_heartbeat_piggyback>
      </qos>
      <throughputController><bytesPerPeriod>262144</bytesPerPeriod><periodMillisecs>10</periodMillisecs></throughputController>
      <historyMemoryPolicy>DYNAMIC_REUSABLE</historyMemoryPolicy>
    </data_writer>
    <data_reader profile_name="rt/qtraj/plan_reply">
      <topic><historyQos><kind>KEEP_ALL</kind></historyQos></topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>1</sec></max_blocking_time></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
      <historyMemoryPolicy>DYNAMIC_REUSABLE</historyMemoryPolicy>
    </data_reader>

    <!-- rt/qtraj/mpc_open (MpcOpenRequest_): written by the client, read by the server. -->
    <topic profile_name="rt/qtraj/mpc_open"><historyQos><kind>KEEP_ALL</kind></historyQos></topic>
    <data_writer profile_name="rt/qtraj/mpc_open">
      <topic><historyQos><kind>KEEP_ALL</kind></historyQos></topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>1</sec></max_blocking_time></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <data_sharing><kind>OFF</kind></data_sharing>
        <publishMode><kind>ASYNCHRONOUS</kind></publishMode>
        <disable_heartbeat_piggyback>true</disable_heartbeat_piggyback>
      </qos>
      <throughputController><bytesPerPeriod>262144</bytesPerPeriod><periodMillisecs>10</periodMillisecs></throughputController>
      <historyMemoryPolicy>DYNAMIC_REUSABLE</historyMemoryPolicy>
    </data_writer>
    <data_reader profile_name="rt/qtraj/mpc_open">
      <topic><historyQos><kind>KEEP_ALL</kind></historyQos></topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>1</sec></max_blocking_time></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
      <historyMemoryPolicy>DYNAMIC_REUSABLE</historyMemoryPolicy>
    </data_reader>

    <!-- rt/qtraj/mpc_request (MpcRequest_): written by the client, read by the server. -->
    <topic profile_name="rt/qtraj/mpc_request"><historyQos><kind>KEEP_ALL</kind></historyQos></topic>
    <data_writer profile_name="rt/qtraj/mpc_request">
      <topic><historyQos><kind>KEEP_ALL</kind></historyQos></topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>1</sec></max_blocking_time></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
    </data_writer>
    <data_reader profile_name="rt/qtraj/mpc_request">
      <topic><historyQos><kind>KEEP_ALL</kind></historyQos></topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>1</sec></max_blocking_time></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
    </data_reader>

    <!-- rt/qtraj/mpc_reply (MpcReply_): written by the server, read by the client. -->
    <topic profile_name="rt/qtraj/mpc_reply"><historyQos><kind>KEEP_ALL</kind></historyQos></topic>
    <data_writer profile_name="rt/qtraj/mpc_reply">
      <topic><historyQos><kind>KEEP_ALL</kind></historyQos></topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>1</sec></max_blocking_time></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
    </data_writer>
    <data_reader profile_name="rt/qtraj/mpc_reply">
      <topic><historyQos><kind>KEEP_ALL</kind></historyQos></topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>1</sec></max_blocking_time></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
    </data_reader>

    <!-- rt/qtraj/server_status (ServerStatus_): written by the server, read by the client. -->
    <topic profile_name="rt/qtraj/server_status"><historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos></topic>
    <data_writer profile_name="rt/qtraj/server_status">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos></topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>1</sec></max_blocking_time></reliability>
        <durability><kind>TRANSIENT_LOCAL</kind></durability>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
    </data_writer>
    <data_reader profile_name="rt/qtraj/server_status">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos></topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>1</sec></max_blocking_time></reliability>
        <durability><kind>TRANSIENT_LOCAL</kind></durability>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
    </data_reader>
  </profiles>
</dds>
