// The electrode reading of the SkinGrip board: the time an electrode takes to charge and
// discharge through its resistor, counted in loop iterations.
//
// Each electrode is a capacitor C (the copper foil, its lead and the receive pin, plus whatever
// skin is near) charged from the common send pin through its own resistor R (5 MOhm). One cycle:
//   1. discharge: the receive pin driven LOW, then released to an input without pull-up;
//   2. the send pin goes HIGH; count until the receive pin reads HIGH (its voltage crossed the
//      input's threshold, about half the supply): about R*C*ln 2;
//   3. the receive pin is driven HIGH for an instant (the node topped up to the supply), then
//      released; the send pin goes LOW; count until the receive pin reads LOW: about R*C*ln 2 again.
// A reading is the sum of the counts over SAMPLES cycles, so it grows with C: more skin, more
// counts. This is the charge-transfer method of the CapacitiveSensor library (Paul Badger),
// measured here by the firmware's own code (the library is not in Debian; what CI builds and
// simulates is then exactly what a lab flashes). Counting runs with interrupts on (millis()
// stays exact; the timer's interrupt adds a few counts of noise); only the pin changes that must
// happen together are made with interrupts off.
//
// A reading whose count reaches TIMEOUT_COUNTS is abandoned and reported as -2, as the library
// reports its timeout: the host reads it as a missing reading. TIMEOUT_COUNTS bounds how long
// one reading can take, so that the board's 8 readings always fit in its 100 ms period.
#pragma once

struct ChargeTimePin {
  uint8_t bit;
  volatile uint8_t *in;
  volatile uint8_t *out;
  volatile uint8_t *mode;
};

static inline ChargeTimePin charge_time_pin(uint8_t pin) {
  uint8_t port = digitalPinToPort(pin);
  ChargeTimePin p = {digitalPinToBitMask(pin), portInputRegister(port), portOutputRegister(port), portModeRegister(port)};
  return p;
}

// The sum of `samples` charge + discharge counts of the receive pin `rx`, charged from `tx`;
// -2 once the count reaches `timeout_counts`.
static long charge_time(const ChargeTimePin &tx, const ChargeTimePin &rx, uint8_t samples, long timeout_counts) {
  long total = 0;
  for (uint8_t s = 0; s < samples; s++) {
    noInterrupts();
    *tx.out &= ~tx.bit;           // send LOW
    *rx.out &= ~rx.bit;           // receive pin driven LOW: the node discharged
    *rx.mode |= rx.bit;
    interrupts();
    delayMicroseconds(10);
    noInterrupts();
    *rx.mode &= ~rx.bit;          // released: an input, no pull-up (its output bit is 0)
    *tx.out |= tx.bit;            // send HIGH: the node charges through R
    interrupts();
    while (!(*rx.in & rx.bit) && total < timeout_counts) {
      total++;
    }
    noInterrupts();
    *rx.out |= rx.bit;            // topped up: the receive pin driven HIGH for an instant
    *rx.mode |= rx.bit;
    *rx.mode &= ~rx.bit;          // released (its output bit is 1: the pull-up is on) ...
    *rx.out &= ~rx.bit;           // ... and off
    *tx.out &= ~tx.bit;           // send LOW: the node discharges through R
    interrupts();
    while ((*rx.in & rx.bit) && total < timeout_counts) {
      total++;
    }
    if (total >= timeout_counts) {
      return -2;
    }
  }
  return total;
}
