#pragma once
// What the DDS tests that use the client library share beside dds_test_util.hpp: client options
// on a test's own domain, and elapsed time.
#include <chrono>

#include "client/qtraj_client.hpp"
#include "dds_test_util.hpp"

namespace qtraj::test {

using Clock = std::chrono::steady_clock;

// A client on domain d that waits up to 10 s for discovery.
inline ClientOptions on_domain(int d) {
  ClientOptions o;
  o.domain = d;
  o.discovery_timeout_s = 10.0;
  return o;
}

inline double since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

}  // namespace qtraj::test
