// host_main.cpp - the DIY firmware's protocol core built for a PC, for the project's tests.
//
//   g++ -O2 -std=c++11 -o diy_host host_main.cpp
//   ./diy_host <keepalive_ms>      (the serial line is stdin/stdout; the test wires a pty to it)
//
// The "mechanism" is a point held by a spring of 400 N/m to (0, 0.1, 0) m: it moves
// by f / k under a force f, so the host sees its forces act.
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include <unistd.h>

#include "diy_protocol.h"

namespace {

class HostHardware : public diy::Hardware {
 public:
  void write(const uint8_t* data, size_t n) override {
    while (n > 0) {
      ssize_t k = ::write(1, data, n);
      if (k <= 0) return;
      data += k; n -= (size_t)k;
    }
  }
  void apply_force(const float f[3]) override { for (int k = 0; k < 3; ++k) force_[k] = f[k]; }
  void read(diy::Reading& r) override {
    const float centre[3] = {0.0f, 0.1f, 0.0f};
    for (int k = 0; k < 3; ++k) { r.position_m[k] = centre[k] + force_[k] / 400.0f; r.velocity_m_s[k] = 0.0f; }
    r.buttons = 0;
    r.fault = false;
  }
  uint32_t micros() override {
    timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint32_t)((uint64_t)ts.tv_sec * 1000000ULL + (uint64_t)ts.tv_nsec / 1000ULL);
  }
  float force_[3] = {0, 0, 0};
};

}  // namespace

int main(int argc, char** argv) {
  uint16_t keepalive_ms = (uint16_t)(argc > 1 ? atoi(argv[1]) : 100);
  diy::Description desc = {"DIY host build", 3, false, keepalive_ms, 1000, 2.0f, 1000.0f, 2.0f, 1.5f,
                           {-0.08f, 0.02f, -0.05f}, {0.08f, 0.18f, 0.05f}};
  HostHardware hw;
  diy::Device device(hw, desc);
  uint8_t buf[256];
  for (;;) {
    pollfd p = {0, POLLIN, 0};
    int ready = ::poll(&p, 1, 1);
    if (ready > 0) {
      ssize_t n = ::read(0, buf, sizeof(buf));
      if (n <= 0) return 0;
      for (ssize_t i = 0; i < n; ++i) device.feed(buf[i]);
    }
    device.poll();
    // report the applied force on stderr when it changes, for the tests
    static float last[3] = {0, 0, 0};
    if (hw.force_[0] != last[0] || hw.force_[1] != last[1] || hw.force_[2] != last[2]) {
      for (int k = 0; k < 3; ++k) last[k] = hw.force_[k];
      fprintf(stderr, "force %g %g %g\n", last[0], last[1], last[2]);
      fflush(stderr);
    }
  }
}
