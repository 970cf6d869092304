// SkinGrip capacitance board: Arduino Nano (ATmega328P, 16 MHz), 8 copper-foil electrodes.
//
// Prints the line format "skingrip-v1" at 10 Hz on USB serial, 115200 baud:
//
//     $SG,<seq>,<ms>,<v1>,...,<v8>*<HH>\r\n
//
// seq: line counter from 0 at reset; ms: millis() when the electrodes were read;
// v1..v8: CapacitiveSensor raw sums, electrode 1 first (-2 = the reading timed out);
// HH: XOR of every byte between '$' and '*', two upper-case hex digits.
// The one definition of the format is skingrip_cli/rig/capboard.py; keep this in step with it.
// Wiring (5 MOhm from the send pin to each receive pin): see firmware/README.md.
//
// Needs the CapacitiveSensor library (Paul Badger / Paul Stoffregen), Library Manager: "CapacitiveSensor".

#include <CapacitiveSensor.h>

static const uint8_t SEND_PIN = 2;              // common send pin, one 5 MOhm resistor per electrode
static const uint8_t N_ELECTRODES = 8;
static const uint8_t SAMPLES = 30;              // charge cycles summed per reading
static const unsigned long PERIOD_MS = 100;     // 10 Hz
static const unsigned long TIMEOUT_MS = 10;     // a reading slower than this reports -2 (8 x 10 ms < 100 ms)

// Electrode n (paper Fig. 2c numbering) is read on receive pin D(n+2):
// 1 left top D3, 2 left middle D4, 3 left bottom D5, 4 right top D6, 5 right middle D7,
// 6 right bottom D8, 7 left inner D9, 8 right inner D10.
CapacitiveSensor electrodes[N_ELECTRODES] = {
  CapacitiveSensor(SEND_PIN, 3),
  CapacitiveSensor(SEND_PIN, 4),
  CapacitiveSensor(SEND_PIN, 5),
  CapacitiveSensor(SEND_PIN, 6),
  CapacitiveSensor(SEND_PIN, 7),
  CapacitiveSensor(SEND_PIN, 8),
  CapacitiveSensor(SEND_PIN, 9),
  CapacitiveSensor(SEND_PIN, 10),
};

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

void setup() {
  Serial.begin(115200);
  for (uint8_t i = 0; i < N_ELECTRODES; i++) {
    // Raw sums are never auto-calibrated (only capacitiveSensor() is); switch it off anyway so
    // nobody gets a drifting baseline by changing the call: the host calibrates C_min/C_max.
    electrodes[i].set_CS_AutocaL_Millis(0xFFFFFFFF);
    electrodes[i].set_CS_Timeout_Millis(TIMEOUT_MS);
  }
  Serial.print(F("# skingrip-v1 board=arduino-nano electrodes=8 rate_hz=10\r\n"));
  next_ms = millis();
}

void loop() {
  // Fixed-rate schedule: wait for the next 100 ms mark (unsigned arithmetic survives the wrap).
  while ((long)(millis() - next_ms) < 0) {
  }
  next_ms += PERIOD_MS;
  if ((long)(millis() - next_ms) > (long)PERIOD_MS) {
    next_ms = millis();  // fell behind (slow readings): restart the schedule rather than burst
  }
  unsigned long ms = millis();
  long values[N_ELECTRODES];
  for (uint8_t i = 0; i < N_ELECTRODES; i++) {
    values[i] = electrodes[i].capacitiveSensorRaw(SAMPLES);  // -2 on timeout, -1 bad pin
  }
  print_line(ms, values);
}
