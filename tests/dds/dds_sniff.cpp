// dds_sniff: a bare DDS participant in one partition that tries to read what a qtraj server
// publishes there (plan and MPC replies, progress, heartbeats) and to create a request writer,
// as an eavesdropping or intruding member of the domain would. For the secured partitions test
// (tests/dds/dds_partitions_security_test.sh); CYCLONEDDS_URI gives its identity.
//
//   dds_sniff --domain N --partition P --stop-file PATH [--max-seconds S]
//
// The partition is set as given (wildcards included: "*" asks for every partition). Prints
// "matched" once its plan-reply reader has matched a writer, and at the end one line:
//   readers=created|refused writer=created|refused plan_reply=N mpc_reply=N plan_feedback=N server_status=N
// Exit code 0 (also when refused: that is a result), 2 for a bad command line.
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>

#include "idl/qtraj_dds.hpp"

namespace {

using namespace qtraj::dds;

template <class T>
int take_count(dds_entity_t reader) {
  int count = 0;
  for (;;) {
    void* samples[16] = {nullptr};
    dds_sample_info_t infos[16];
    const dds_return_t n = dds_take(reader, samples, infos, 16, 16);
    if (n <= 0) return count;
    for (dds_return_t i = 0; i < n; ++i) count += infos[i].valid_data ? 1 : 0;
    dds_return_loan(reader, samples, n);
  }
}

}  // namespace

int main(int argc, char** argv) {
  int domain = -1;
  double max_seconds = 120.0;
  std::string partition, stop_file;
  bool have_partition = false;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string k = argv[i], v = argv[i + 1];
    if (k == "--domain") domain = std::atoi(v.c_str());
    else if (k == "--partition") partition = v, have_partition = true;
    else if (k == "--stop-file") stop_file = v;
    else if (k == "--max-seconds") max_seconds = std::atof(v.c_str());
    else {
      std::fprintf(stderr, "dds_sniff: unknown option %s\n", k.c_str());
      return 2;
    }
  }
  if (domain < 0 || stop_file.empty()) {
    std::fprintf(stderr, "usage: dds_sniff --domain N [--partition P] --stop-file PATH [--max-seconds S]\n");
    return 2;
  }
  const dds_entity_t pp = dds_create_participant(static_cast<dds_domainid_t>(domain), nullptr, nullptr);
  if (pp < 0) {
    std::printf("readers=refused writer=refused plan_reply=0 mpc_reply=0 plan_feedback=0 server_status=0 "
                "(dds_create_participant: %s)\n", dds_strretcode(pp));
    return 0;
  }
  Topics topics(pp);
  dds_qos_t* q = dds_create_qos();
  if (have_partition) dds_qset_partition1(q, partition.c_str());
  const dds_entity_t sub = dds_create_subscriber(pp, q, nullptr);
  const dds_entity_t pub = dds_create_publisher(pp, q, nullptr);
  dds_delete_qos(q);
  if (sub < 0 || pub < 0) {
    std::fprintf(stderr, "dds_sniff: publisher/subscriber: %s\n", dds_strretcode(sub < 0 ? sub : pub));
    return 3;
  }
  auto reader = [&](dds_entity_t topic, QosKind kind) {
    Qos rq;
    switch (kind) {
      case QosKind::kRequestReply: set_request_reply_qos(rq.get()); break;
      case QosKind::kFeedback: set_feedback_qos(rq.get()); break;
      case QosKind::kStatus: set_status_qos(rq.get()); break;
    }
    return dds_create_reader(sub, topic, rq.get(), nullptr);
  };
  const dds_entity_t plan_r = reader(topics.plan_reply.get(), QosKind::kRequestReply);
  const dds_entity_t mpc_r = reader(topics.mpc_reply.get(), QosKind::kRequestReply);
  const dds_entity_t feedback_r = reader(topics.plan_feedback.get(), QosKind::kFeedback);
  const dds_entity_t status_r = reader(topics.server_status.get(), QosKind::kStatus);
  const bool readers_ok = plan_r > 0 && mpc_r > 0 && feedback_r > 0 && status_r > 0;
  std::string why;
  for (dds_entity_t r : {plan_r, mpc_r, feedback_r, status_r})
    if (r < 0 && why.empty()) why = std::string(" (reader: ") + dds_strretcode(r) + ")";
  Qos wq;
  set_request_reply_qos(wq.get());
  const dds_entity_t plan_w = dds_create_writer(pub, topics.plan_request.get(), wq.get(), nullptr);
  if (plan_w < 0) why += std::string(" (writer: ") + dds_strretcode(plan_w) + ")";

  int plan = 0, mpc = 0, feedback = 0, status = 0;
  bool matched = false;
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(max_seconds);
  for (;;) {
    if (readers_ok) {
      plan += take_count<qtraj_msg_dds__PlanReply_>(plan_r);
      mpc += take_count<qtraj_msg_dds__MpcReply_>(mpc_r);
      feedback += take_count<qtraj_msg_dds__PlanFeedback_>(feedback_r);
      status += take_count<qtraj_msg_dds__ServerStatus_>(status_r);
      dds_instance_handle_t h[4];
      if (!matched && dds_get_matched_publications(plan_r, h, 4) > 0) {
        matched = true;
        std::printf("matched\n");
        std::fflush(stdout);
      }
    }
    if (access(stop_file.c_str(), F_OK) == 0 || std::chrono::steady_clock::now() > end) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  std::printf("readers=%s writer=%s plan_reply=%d mpc_reply=%d plan_feedback=%d server_status=%d%s\n",
              readers_ok ? "created" : "refused", plan_w > 0 ? "created" : "refused", plan, mpc, feedback, status,
              why.c_str());
  dds_delete(pp);
  return 0;
}
