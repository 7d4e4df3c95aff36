// hid_protocol.h - device side of the skin-palpation raw-HID report format, version 1.
//
// Specification: devices/PROTOCOL.md (section 2).  Portable C++ (no USB-stack headers): the
// sketch (hid_haptic.ino, TinyUSB on RP2040 / SAMD / nRF / ESP32-S3) wraps it, and the
// project's tests build it for the PC and compare its reports with the Python codec.
//
// Reports are 64 bytes including the report id; bytes 62-63 are a CRC-16/CCITT-FALSE
// (little-endian) over bytes 0-61.  Floats are IEEE-754 binary32, little-endian.
#pragma once

#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

namespace hidp {

const uint8_t VERSION = 1;
const size_t REPORT_SIZE = 64;  // including the report id
enum ReportId : uint8_t { REPORT_STATE = 0x01, REPORT_FORCE = 0x02, REPORT_DESCRIPTION = 0x03 };
enum Status : uint8_t { ST_FORCE_ON = 1, ST_WATCHDOG = 2, ST_CLAMPED = 4, ST_FAULT = 8 };

// The USB HID report descriptor (devices.hid.REPORT_DESCRIPTOR; a test compares the two):
// vendor page 0xFF00, usage 1; report 1 input, 2 output, 3 feature, 63 bytes each after the id.
static const uint8_t REPORT_DESCRIPTOR[] = {
  0x06, 0x00, 0xFF, 0x09, 0x01, 0xA1, 0x01, 0x15, 0x00, 0x26, 0xFF, 0x00, 0x75, 0x08,
  0x85, REPORT_STATE, 0x95, 63, 0x09, 0x02, 0x81, 0x02,
  0x85, REPORT_FORCE, 0x95, 63, 0x09, 0x03, 0x91, 0x02,
  0x85, REPORT_DESCRIPTION, 0x95, 63, 0x09, 0x04, 0xB1, 0x02,
  0xC0
};

// CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, xorout 0 ("123456789" -> 0x29B1).
inline uint16_t crc16(const uint8_t* data, size_t n) {
  uint16_t crc = 0xFFFF;
  for (size_t i = 0; i < n; ++i) {
    crc ^= (uint16_t)data[i] << 8;
    for (uint8_t bit = 0; bit < 8; ++bit) crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
  }
  return crc;
}

inline void put_f32(uint8_t* p, float v) { memcpy(p, &v, 4); }
inline float get_f32(const uint8_t* p) { float v; memcpy(&v, p, 4); return v; }
inline void put_u16(uint8_t* p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
inline void put_u32(uint8_t* p, uint32_t v) { for (int k = 0; k < 4; ++k) p[k] = (uint8_t)(v >> (8 * k)); }

inline void finish(uint8_t* r) {
  uint16_t crc = crc16(r, REPORT_SIZE - 2);
  r[REPORT_SIZE - 2] = (uint8_t)crc;
  r[REPORT_SIZE - 1] = (uint8_t)(crc >> 8);
}
inline bool crc_ok(const uint8_t* r) {
  return crc16(r, REPORT_SIZE - 2) == (uint16_t)(r[REPORT_SIZE - 2] | (r[REPORT_SIZE - 1] << 8));
}

// What the device tells the host in the DESCRIPTION feature report.
struct Description {
  const char* name;  // at most 12 bytes are sent (the USB product string gives the long name)
  uint8_t dof;
  bool velocity_measured;
  uint16_t keepalive_ms;
  uint16_t rate_hz;
  float max_force_n, max_stiffness_n_per_m, damping_n_s_per_m, physical_damping_n_s_per_m;
  float workspace_min_m[3], workspace_max_m[3];
};

// One reading of the mechanism, project frame (x right, y away, z up), SI units.
struct Reading {
  float position_m[3];
  float velocity_m_s[3];
  uint16_t buttons;
  bool fault;
};

class Hardware {
 public:
  virtual void apply_force(const float force_n[3]) = 0;  // already clamped; zero = motors off
  virtual void read(Reading& out) = 0;
  virtual uint32_t micros() = 0;
  virtual ~Hardware() {}
};

class Device {
 public:
  Device(Hardware& hw, const Description& desc) : hw_(hw), desc_(desc), counter_(0) { start_session(); }

  // DESCRIPTION feature report (report id included); reading it starts a session:
  // force off, echoed seq 0.
  void description_report(uint8_t* r) {
    start_session();
    memset(r, 0, REPORT_SIZE);
    r[0] = REPORT_DESCRIPTION; r[1] = VERSION; r[2] = desc_.dof; r[3] = desc_.velocity_measured ? 1 : 0;
    put_u16(r + 4, desc_.keepalive_ms); put_u16(r + 6, desc_.rate_hz);
    put_f32(r + 8, desc_.max_force_n); put_f32(r + 12, desc_.max_stiffness_n_per_m);
    put_f32(r + 16, desc_.damping_n_s_per_m); put_f32(r + 20, desc_.physical_damping_n_s_per_m);
    for (int k = 0; k < 3; ++k) { put_f32(r + 24 + 4 * k, desc_.workspace_min_m[k]); put_f32(r + 36 + 4 * k, desc_.workspace_max_m[k]); }
    size_t n = strlen(desc_.name);
    memcpy(r + 48, desc_.name, n > 12 ? 12 : n);
    finish(r);
  }

  // A FORCE output report (report id included, 64 bytes) from the host; false if refused
  // (wrong id or length, bad CRC, non-finite force): then nothing changes, as the spec says.
  bool force_report(const uint8_t* r, size_t n) {
    if (n != REPORT_SIZE || r[0] != REPORT_FORCE || !crc_ok(r)) return false;
    float f[3];
    for (int k = 0; k < 3; ++k) { f[k] = get_f32(r + 4 + 4 * k); if (!isfinite(f[k])) return false; }
    float norm = sqrtf(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);
    seq_ = r[1];
    last_host_us_ = hw_.micros();
    if (watchdog_tripped_ && norm > 0.0f) {  // latched after a keep-alive cut: the motors stay off
      clamped_ = false;                      // (and the watchdog bit set) until the host commands zero
      return true;
    }
    clamped_ = norm > desc_.max_force_n;
    if (clamped_) for (int k = 0; k < 3; ++k) f[k] *= desc_.max_force_n / norm;
    watchdog_tripped_ = false;
    force_on_ = f[0] != 0 || f[1] != 0 || f[2] != 0;
    hw_.apply_force(f);
    return true;
  }

  // The next STATE input report (report id included): after every FORCE and at the servo rate.
  void state_report(uint8_t* r) {
    Reading s;
    hw_.read(s);
    if (s.fault && force_on_) zero();
    memset(r, 0, REPORT_SIZE);
    r[0] = REPORT_STATE; r[1] = ++counter_; r[2] = seq_;
    r[3] = (uint8_t)((force_on_ ? ST_FORCE_ON : 0) | (watchdog_tripped_ ? ST_WATCHDOG : 0) |
                     (clamped_ ? ST_CLAMPED : 0) | (s.fault ? ST_FAULT : 0));
    put_u16(r + 4, s.buttons); put_u32(r + 6, hw_.micros());
    for (int k = 0; k < 3; ++k) {
      put_f32(r + 10 + 4 * k, s.position_m[k]);
      put_f32(r + 22 + 4 * k, desc_.velocity_measured ? s.velocity_m_s[k] : NAN);
    }
    finish(r);
  }

  // Call every pass of the main loop: the keep-alive (force off after keepalive_ms without a
  // valid FORCE report).
  void poll() {
    if (force_on_ && (uint32_t)(hw_.micros() - last_host_us_) > (uint32_t)desc_.keepalive_ms * 1000UL) {
      zero();
      watchdog_tripped_ = true;
    }
  }

  bool force_on() const { return force_on_; }

 private:
  void zero() {
    static const float z[3] = {0, 0, 0};
    hw_.apply_force(z);
    force_on_ = false;
  }
  void start_session() { seq_ = 0; clamped_ = false; watchdog_tripped_ = false; last_host_us_ = 0; zero(); }

  Hardware& hw_;
  Description desc_;
  uint8_t counter_, seq_;
  bool force_on_, clamped_, watchdog_tripped_;
  uint32_t last_host_us_;
};

}  // namespace hidp
