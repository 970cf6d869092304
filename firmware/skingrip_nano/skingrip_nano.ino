// SkinGrip capacitance board: Arduino Nano (ATmega328P, 16 MHz), 8 copper-foil electrodes.
//
// Prints the line format "skingrip-v1" at 10 Hz on USB serial, 115200 baud:
//
//     $SG,<seq>,<ms>,<v1>,...,<v8>*<HH>\r\n
//
// seq: line counter from 0 at reset; ms: millis() when the electrodes were read;
// v1..v8: charge-time counts, electrode 1 first (-2 = the reading timed out; charge_time.h);
// HH: XOR of every byte between '$' and '*', two upper-case hex digits.
// The banner ("# skingrip-v1 board=... firmware=NAME version=X.Y.Z") comes at reset and again
// whenever the host sends '?' (the identity query; any other byte is ignored): the tool checks
// it is talking to this board and this firmware (skingrip doctor, the hardware rig).
// The one definition of the format is skingrip_cli/rig/capboard.py; keep this in step with it.
// Wiring (5 MOhm from the send pin to each receive pin): see firmware/README.md.
// Builds with the Arduino AVR core alone (firmware/Makefile, or the Arduino IDE: board "Arduino Nano").

#include "charge_time.h"

#define FIRMWARE_NAME "skingrip-nano"
#define FIRMWARE_VERSION "2.1.0"

// Chosen from the simulated sweep in firmware/README.md ("Samples and timeout"); the Makefile can
// override them (make SAMPLES=.. TIMEOUT_COUNTS=..) for that sweep.
#ifndef SKINGRIP_SAMPLES
#define SKINGRIP_SAMPLES 2
#endif
#ifndef SKINGRIP_TIMEOUT_COUNTS
#define SKINGRIP_TIMEOUT_COUNTS 4000L
#endif

static const uint8_t SEND_PIN = 2;              // common send pin, one 5 MOhm resistor per electrode
static const uint8_t N_ELECTRODES = 8;
static const uint8_t SAMPLES = SKINGRIP_SAMPLES;     // charge cycles summed per reading
static const unsigned long PERIOD_MS = 100;          // 10 Hz
static const long TIMEOUT_COUNTS = SKINGRIP_TIMEOUT_COUNTS;  // a reading reaching this count reports -2

// Electrode n (paper Fig. 2c numbering) is read on receive pin D(n+2):
// 1 left top D3, 2 left middle D4, 3 left bottom D5, 4 right top D6, 5 right middle D7,
// 6 right bottom D8, 7 left inner D9, 8 right inner D10.
static const uint8_t RECEIVE_PINS[N_ELECTRODES] = {3, 4, 5, 6, 7, 8, 9, 10};
static ChargeTimePin send_pin, receive_pins[N_ELECTRODES];

static unsigned long seq = 0;
static unsigned long next_ms = 0;
static char line[160];

static void print_line(unsigned long ms, const long *values) {
  int n = snprintf(line, sizeof line, "$SG,%lu,%lu", seq, ms);
  for (uint8_t i = 0; i < N_ELECTRODES && n < (int)sizeof line; i++) {
    n += snprintf(line + n, sizeof line - n, ",%ld", values[i]);
  }
  uint8_t x = 0;
  for (int k = 1; k < n; k++) {   // every byte after '$' up to (not including) '*'
    x ^= (uint8_t)line[k];
  }
  snprintf(line + n, sizeof line - n, "*%02X\r\n", x);
  Serial.print(line);
  seq++;
}

static void print_banner() {
  Serial.print(F("# skingrip-v1 board=arduino-nano electrodes=8 rate_hz=10 firmware=" FIRMWARE_NAME
                 " version=" FIRMWARE_VERSION "\r\n"));
}

// The host's identity query: '?' -> the banner, between two lines (never inside one).
static void answer_queries() {
  while (Serial.available() > 0) {
    if (Serial.read() == '?') {
      print_banner();
    }
  }
}

void setup() {
  Serial.begin(115200);
  // the send pin an output (LOW), each receive pin an input without pull-up; no baseline is
  // kept on the board: the host calibrates C_min / C_max
  pinMode(SEND_PIN, OUTPUT);
  digitalWrite(SEND_PIN, LOW);
  send_pin = charge_time_pin(SEND_PIN);
  for (uint8_t i = 0; i < N_ELECTRODES; i++) {
    pinMode(RECEIVE_PINS[i], INPUT);
    receive_pins[i] = charge_time_pin(RECEIVE_PINS[i]);
  }
  print_banner();
  next_ms = millis();
}

void loop() {
  // Fixed-rate schedule: wait for the next 100 ms mark (unsigned arithmetic survives the wrap).
  while ((long)(millis() - next_ms) < 0) {
    answer_queries();
  }
  next_ms += PERIOD_MS;
  if ((long)(millis() - next_ms) > (long)PERIOD_MS) {
    next_ms = millis();  // fell behind (slow readings): restart the schedule rather than burst
  }
  unsigned long ms = millis();
  long values[N_ELECTRODES];
  for (uint8_t i = 0; i < N_ELECTRODES; i++) {
    values[i] = charge_time(send_pin, receive_pins[i], SAMPLES, TIMEOUT_COUNTS);  // -2 on timeout
  }
  print_line(ms, values);
}
