// diy_protocol.h - device side of the skin-palpation DIY serial protocol, version 1.
//
// Specification: devices/PROTOCOL.md (section 1).  Portable C++ (no Arduino headers), so the
// same file runs in the sketch (diy_haptic.ino) and in the host build used by the project's
// tests (host_main.cpp), which drive it with the Python driver over a pseudo-terminal.
//
// Wire: frames are 0x00, COBS(packet), 0x00; packet = type u8, seq u8, body, CRC-16/CCITT-FALSE
// (little-endian).  Floats are IEEE-754 binary32, little-endian: memcpy is correct on AVR and
// ARM (both little-endian); a big-endian port must swap bytes in put_f32 / get_f32.
#pragma once

#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

namespace diy {

const uint8_t VERSION = 1;
const size_t MAX_PACKET = 128;

enum MsgType : uint8_t {
  HELLO = 0x01, FORCE = 0x02, POLL = 0x03, KEEPALIVE = 0x04,
  HELLO_REPLY = 0x81, STATE = 0x82, ERROR_MSG = 0x8E, HEARTBEAT = 0x8F
};
enum ErrorCode : uint8_t { ERR_CRC = 1, ERR_TYPE = 2, ERR_LENGTH = 3, ERR_VERSION = 4, ERR_NO_HELLO = 5 };
enum Status : uint8_t { ST_FORCE_ON = 1, ST_WATCHDOG = 2, ST_CLAMPED = 4, ST_FAULT = 8 };

// CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, xorout 0 ("123456789" -> 0x29B1).
inline uint16_t crc16(const uint8_t* data, size_t n) {
  uint16_t crc = 0xFFFF;
  for (size_t i = 0; i < n; ++i) {
    crc ^= (uint16_t)data[i] << 8;
    for (uint8_t bit = 0; bit < 8; ++bit) crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
  }
  return crc;
}

// COBS encode n bytes into out (room for n + n/254 + 1 bytes); returns the encoded length.
inline size_t cobs_encode(const uint8_t* in, size_t n, uint8_t* out) {
  size_t code_at = 0, o = 1;
  uint8_t code = 1;
  for (size_t i = 0; i < n; ++i) {
    if (in[i] == 0) {
      out[code_at] = code; code_at = o++; code = 1;
    } else {
      out[o++] = in[i];
      if (++code == 0xFF) { out[code_at] = code; code_at = o++; code = 1; }
    }
  }
  out[code_at] = code;
  return o;
}

// COBS decode one block (no delimiters); returns the decoded length or -1 when malformed.
inline int cobs_decode(const uint8_t* in, size_t n, uint8_t* out, size_t cap) {
  if (n == 0) return -1;
  size_t i = 0, o = 0;
  while (i < n) {
    uint8_t code = in[i];
    if (code == 0 || i + code > n) return -1;
    ++i;
    for (uint8_t k = 1; k < code; ++k) {
      if (in[i] == 0 || o >= cap) return -1;
      out[o++] = in[i++];
    }
    if (code < 0xFF && i < n) {
      if (o >= cap) return -1;
      out[o++] = 0;
    }
  }
  return (int)o;
}

inline void put_f32(uint8_t* p, float v) { memcpy(p, &v, 4); }
inline float get_f32(const uint8_t* p) { float v; memcpy(&v, p, 4); return v; }
inline void put_u16(uint8_t* p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
inline void put_u32(uint8_t* p, uint32_t v) { for (int k = 0; k < 4; ++k) p[k] = (uint8_t)(v >> (8 * k)); }

// What the device tells the host in HELLO_REPLY (section 1.5).
struct Description {
  const char* name;
  uint8_t dof;
  bool velocity_measured;
  uint16_t keepalive_ms;
  uint16_t rate_hz;
  float max_force_n, max_stiffness_n_per_m, damping_n_s_per_m;
  float physical_damping_n_s_per_m;  // the mechanism's own viscous damping (passivity: b > K T / 2)
  float workspace_min_m[3], workspace_max_m[3];
};

// One reading of the mechanism, in the project frame (x right, y away, z up), SI units.
struct Reading {
  float position_m[3];
  float velocity_m_s[3];  // ignored when Description::velocity_measured is false
  uint16_t buttons;
  bool fault;
};

// The board: the serial port, the motors, the sensors, the clock.
class Hardware {
 public:
  virtual void write(const uint8_t* data, size_t n) = 0;
  virtual void apply_force(const float force_n[3]) = 0;  // already clamped; zero = motors off
  virtual void read(Reading& out) = 0;
  virtual uint32_t micros() = 0;
  virtual ~Hardware() {}
};

class Device {
 public:
  Device(Hardware& hw, const Description& desc) : hw_(hw), desc_(desc) { reset(); }

  void reset() {
    greeted_ = false; rx_len_ = 0; overflow_ = false; has_last_ = false;
    watchdog_tripped_ = false; clamped_ = false; zero();
  }

  // Call with every byte received from the host.
  void feed(uint8_t byte) {
    if (byte == 0) {
      if (rx_len_ > 0 && !overflow_) handle_frame();
      rx_len_ = 0; overflow_ = false;
    } else if (!overflow_) {
      if (rx_len_ < sizeof(rx_)) rx_[rx_len_++] = byte; else overflow_ = true;
    }
  }

  // Call every pass of loop(): the keep-alive watchdog (rule 1.7.4).
  void poll() {
    if (force_on_ && (uint32_t)(hw_.micros() - last_host_us_) > (uint32_t)desc_.keepalive_ms * 1000UL) {
      zero();
      watchdog_tripped_ = true;
    }
  }

  bool force_on() const { return force_on_; }

 private:
  void zero() {
    const float none[3] = {0, 0, 0};
    hw_.apply_force(none);
    force_on_ = false;
  }

  void send(uint8_t type, uint8_t seq, const uint8_t* body, size_t n, bool remember) {
    uint8_t packet[MAX_PACKET];
    packet[0] = type; packet[1] = seq;
    memcpy(packet + 2, body, n);
    put_u16(packet + 2 + n, crc16(packet, 2 + n));
    uint8_t* frame = remember ? last_frame_ : tx_;
    frame[0] = 0;
    size_t len = cobs_encode(packet, 4 + n, frame + 1);
    frame[1 + len] = 0;
    if (remember) last_len_ = len + 2;
    hw_.write(frame, len + 2);
  }

  void send_error(uint8_t seq, uint8_t code) { send(ERROR_MSG, seq, &code, 1, false); }

  void send_hello(uint8_t seq) {
    uint8_t b[48 + 32];
    size_t name_len = strlen(desc_.name);
    if (name_len > 32) name_len = 32;
    b[0] = VERSION; b[1] = desc_.dof; b[2] = desc_.velocity_measured ? 1 : 0;
    put_u16(b + 3, desc_.keepalive_ms); put_u16(b + 5, desc_.rate_hz);
    put_f32(b + 7, desc_.max_force_n); put_f32(b + 11, desc_.max_stiffness_n_per_m);
    put_f32(b + 15, desc_.damping_n_s_per_m); put_f32(b + 19, desc_.physical_damping_n_s_per_m);
    for (int k = 0; k < 3; ++k) { put_f32(b + 23 + 4 * k, desc_.workspace_min_m[k]); put_f32(b + 35 + 4 * k, desc_.workspace_max_m[k]); }
    b[47] = (uint8_t)name_len;
    memcpy(b + 48, desc_.name, name_len);
    send(HELLO_REPLY, seq, b, 48 + name_len, false);
  }

  void send_state(uint8_t seq) {
    Reading r;
    hw_.read(r);
    uint8_t b[31];
    put_u32(b, hw_.micros());
    for (int k = 0; k < 3; ++k) {
      put_f32(b + 4 + 4 * k, r.position_m[k]);
      put_f32(b + 16 + 4 * k, desc_.velocity_measured ? r.velocity_m_s[k] : NAN);
    }
    put_u16(b + 28, r.buttons);
    b[30] = (uint8_t)((force_on_ ? ST_FORCE_ON : 0) | (watchdog_tripped_ ? ST_WATCHDOG : 0) |
                      (clamped_ ? ST_CLAMPED : 0) | (r.fault ? ST_FAULT : 0));
    send(STATE, seq, b, sizeof(b), true);
  }

  void command(const uint8_t* body) {
    float f[3];
    for (int k = 0; k < 3; ++k) f[k] = get_f32(body + 4 * k);
    float norm = sqrtf(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);
    if (watchdog_tripped_ && norm > 0.0f) {  // latched after a keep-alive cut: the motors stay off
      clamped_ = false;                      // (and bit 1 set) until the host commands zero
      return;
    }
    clamped_ = norm > desc_.max_force_n;
    if (clamped_) for (int k = 0; k < 3; ++k) f[k] *= desc_.max_force_n / norm;
    hw_.apply_force(f);
    force_on_ = norm > 0.0f;
    watchdog_tripped_ = false;
  }

  void handle_frame() {
    uint8_t packet[MAX_PACKET];
    int n = cobs_decode(rx_, rx_len_, packet, sizeof(packet));
    if (n < 4) { send_error(0, ERR_CRC); return; }
    uint16_t sent = (uint16_t)(packet[n - 2] | (packet[n - 1] << 8));
    if (crc16(packet, (size_t)n - 2) != sent) { send_error(0, ERR_CRC); return; }
    uint8_t type = packet[0], seq = packet[1];
    const uint8_t* body = packet + 2;
    size_t len = (size_t)n - 4;
    last_host_us_ = hw_.micros();  // every valid packet feeds the keep-alive
    switch (type) {
      case HELLO:
        if (len < 1 || body[0] != VERSION) { send_error(seq, ERR_VERSION); return; }
        greeted_ = true; has_last_ = false; watchdog_tripped_ = false; zero();
        send_hello(seq);
        return;
      case KEEPALIVE:
        return;
      case FORCE:
      case POLL:
        break;
      default:
        send_error(seq, ERR_TYPE);
        return;
    }
    if (!greeted_) { send_error(seq, ERR_NO_HELLO); return; }
    if (has_last_ && last_type_ == type && last_seq_ == seq) {  // a repeated request (1.3)
      hw_.write(last_frame_, last_len_);
      return;
    }
    if (type == FORCE) {
      if (len != 12) { send_error(seq, ERR_LENGTH); return; }
      for (int k = 0; k < 3; ++k) if (!isfinite(get_f32(body + 4 * k))) { send_error(seq, ERR_LENGTH); return; }
      command(body);
    } else if (len != 0) {
      send_error(seq, ERR_LENGTH);
      return;
    }
    send_state(seq);
    has_last_ = true; last_type_ = type; last_seq_ = seq;
  }

  Hardware& hw_;
  Description desc_;
  uint8_t rx_[MAX_PACKET + 2];
  size_t rx_len_;
  bool overflow_, greeted_, force_on_, watchdog_tripped_, clamped_, has_last_;
  uint8_t last_type_, last_seq_;
  uint32_t last_host_us_ = 0;
  uint8_t tx_[MAX_PACKET + 4];
  uint8_t last_frame_[MAX_PACKET + 4];
  size_t last_len_ = 0;
};

}  // namespace diy
