// Baseline rigid tool capacitance board: Teensy LC, 6 copper-foil electrodes in a 2 x 3 grid.
//
// Prints the line format "skingrip-v1" at 10 Hz on USB serial (USB CDC: the baud rate is ignored;
// the profile says 115200):
//
//     $SG,<seq>,<ms>,<v1>,...,<v6>*<HH>\r\n
//
// seq: line counter from 0 at reset; ms: millis() when the electrodes were read;
// v1..v6: touchRead() values, electrode 1 first; HH: XOR of every byte between '$' and '*',
// two upper-case hex digits. The one definition of the format is skingrip_cli/rig/capboard.py.
// touchRead uses the Teensy's touch-sense hardware: no resistors. Wiring: firmware/README.md.
//
// Build with Teensyduino (board "Teensy LC", USB type "Serial").

static const uint8_t N_ELECTRODES = 6;
static const unsigned long PERIOD_MS = 100;   // 10 Hz

// Electrode n (paper Fig. 2g numbering) -> touch pin:
// 1 left top 15, 2 left middle 16, 3 left bottom 17, 4 right top 18, 5 right middle 19, 6 right bottom 22.
static const uint8_t TOUCH_PINS[N_ELECTRODES] = {15, 16, 17, 18, 19, 22};

static unsigned long seq = 0;
static unsigned long next_ms = 0;
static char line[128];

static void print_line(unsigned long ms, const long *values) {
  int n = snprintf(line, sizeof line, "$SG,%lu,%lu", seq, ms);
  for (uint8_t i = 0; i < N_ELECTRODES && n < (int)sizeof line; i++) {
    n += snprintf(line + n, sizeof line - n, ",%ld", values[i]);
  }
  uint8_t x = 0;
  for (int k = 1; k < n; k++) {
    x ^= (uint8_t)line[k];
  }
  snprintf(line + n, sizeof line - n, "*%02X\r\n", x);
  Serial.print(line);
  seq++;
}

#define FIRMWARE_NAME "skingrip-teensylc"
#define FIRMWARE_VERSION "1.2.0"

static void print_banner() {
  Serial.print("# skingrip-v1 board=teensy-lc electrodes=6 rate_hz=10 firmware=" FIRMWARE_NAME " version=" FIRMWARE_VERSION "\r\n");
}

// The host's identity query: '?' -> the banner, between two lines (any other byte is ignored).
// USB serial does not reset the Teensy when the port opens, so this is how the host sees it.
static void answer_queries() {
  while (Serial.available() > 0) {
    if (Serial.read() == '?') {
      print_banner();
    }
  }
}

void setup() {
  Serial.begin(115200);
  while (!Serial && millis() < 2000) {
    // give the host a moment to open the port so the banner is seen
  }
  print_banner();
  next_ms = millis();
}

void loop() {
  while ((long)(millis() - next_ms) < 0) {
    answer_queries();
  }
  next_ms += PERIOD_MS;
  if ((long)(millis() - next_ms) > (long)PERIOD_MS) {
    next_ms = millis();
  }
  unsigned long ms = millis();
  long values[N_ELECTRODES];
  for (uint8_t i = 0; i < N_ELECTRODES; i++) {
    values[i] = touchRead(TOUCH_PINS[i]);
  }
  print_line(ms, values);
}
