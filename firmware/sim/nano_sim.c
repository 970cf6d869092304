/*
 * The SkinGrip board in a simulator: the firmware's ELF running on simavr's ATmega328P at
 * 16 MHz, its UART's bytes on stdout, each electrode modelled at the pin level.
 *
 *   nano_sim FIRMWARE.elf [--seconds S] [--r-ohm R] [--pf C1,C2,...,C8] [--stamps]
 *            [--capacitances-from-stdin]
 *
 * The electrode model. Electrode i is a capacitor C_i (pF) between its receive pin (D3..D10)
 * and ground, charged from the send pin (D2) through R (5 MOhm, the wiring guide's). While the
 * receive pin is an output, the pin holds the node at its level (0 or VCC); while it is an input,
 * the node follows
 *     v(t) = v_inf + (v0 - v_inf) exp(-t / tau),
 * with the send pin's level through R and, when the pin's output bit is set (the AVR's pull-up,
 * datasheet: "If PORTxn is written logic one when the pin is configured as an input pin, the
 * pull-up resistor is activated"), VCC through R_PU, in parallel. The pin reads 1 once v rises
 * past VT_RISE and 0 once it falls past VT_FALL (the input's Schmitt trigger: ATmega328P
 * datasheet, "I/O Pin Input Threshold Voltage vs. VCC", typical at 5 V about 2.6 V rising and
 * 2.2 V falling; R_PU 20-50 kOhm, 35 here). Each change of a port's output or direction
 * register is seen as it happens (simavr's IOPORT IRQs); the next threshold crossing is computed
 * in closed form and scheduled as a cycle timer, so the pin changes at the right simulated cycle.
 *
 * --stamps writes "<microseconds> <line-number>" to stderr at every '\n' the UART sends
 * (simulated time). --capacitances-from-stdin reads lines of 8 comma-separated capacitances
 * (pF) from stdin while it runs (a pipe: non-blocking, read between slices of simulated time) and
 * runs until stdin closes; simulated time is paced to real time then. A stdin line "u" followed
 * by hex digits ("u3f") is bytes for the UART's receiver instead (what the host sends the
 * board: '?' is the firmware's identity query), given to simavr's UART as they come.
 */
#define _DEFAULT_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include <simavr/sim_avr.h>
#include <simavr/sim_elf.h>
#include <simavr/sim_irq.h>
#include <simavr/sim_cycle_timers.h>
#include <simavr/avr_ioport.h>
#include <simavr/avr_uart.h>
#include <simavr/avr_extint.h>

#define N 8
#define F_CPU 16000000.0
#define VCC 5.0
#define VT_RISE 2.6
#define VT_FALL 2.2
#define R_PU 35e3

static const char RX_PORT[N] = {'D', 'D', 'D', 'D', 'D', 'B', 'B', 'B'}; /* D3..D7 = PD3..PD7, D8..D10 = PB0..PB2 */
static const int RX_BIT[N] = {3, 4, 5, 6, 7, 0, 1, 2};
#define TX_BIT 2 /* D2 = PD2 */

typedef struct {
  double c;       /* F */
  double v;       /* V at t_last */
  int level;      /* what the pin reads */
} node_t;

static avr_t *avr;
static node_t nodes[N];
static double r_ohm = 5e6;
static uint8_t port_d, ddr_d, port_b, ddr_b;
static avr_cycle_count_t t_last;
static avr_irq_t *pin_irq[N];
static int stamps;
static long lines_out;

static double now_s(void) { return (double)avr->cycle / F_CPU; }

static uint8_t port_of(int i) { return RX_PORT[i] == 'D' ? port_d : port_b; }
static uint8_t ddr_of(int i) { return RX_PORT[i] == 'D' ? ddr_d : ddr_b; }

/* the node's target voltage and time constant while its pin is an input */
static void drive(int i, double *v_inf, double *tau) {
  double g = 1.0 / r_ohm, i_in = ((ddr_d >> TX_BIT) & 1 && (port_d >> TX_BIT) & 1 ? VCC : 0.0) / r_ohm;
  if ((port_of(i) >> RX_BIT[i]) & 1) { /* pull-up on */
    g += 1.0 / R_PU;
    i_in += VCC / R_PU;
  }
  *v_inf = i_in / g;
  *tau = nodes[i].c / g;
}

/* every node's voltage moved on to now, under the registers as they were */
static void advance(void) {
  double dt = (double)(avr->cycle - t_last) / F_CPU;
  t_last = avr->cycle;
  for (int i = 0; i < N; i++) {
    if ((ddr_of(i) >> RX_BIT[i]) & 1) {
      nodes[i].v = ((port_of(i) >> RX_BIT[i]) & 1) ? VCC : 0.0;
      continue;
    }
    double v_inf, tau;
    drive(i, &v_inf, &tau);
    nodes[i].v = v_inf + (nodes[i].v - v_inf) * exp(-dt / tau);
  }
}

static avr_cycle_count_t on_crossing(avr_t *a, avr_cycle_count_t when, void *param);

/* each input pin's level from its node, and a timer at the next crossing */
static void reschedule(void) {
  double next = INFINITY;
  for (int i = 0; i < N; i++) {
    int level = nodes[i].level;
    if (nodes[i].v >= VT_RISE) level = 1;
    else if (nodes[i].v <= VT_FALL) level = 0;
    if ((ddr_of(i) >> RX_BIT[i]) & 1) level = (port_of(i) >> RX_BIT[i]) & 1;
    if (level != nodes[i].level) {
      nodes[i].level = level;
      avr_raise_irq(pin_irq[i], level);
    }
    if ((ddr_of(i) >> RX_BIT[i]) & 1) continue;
    double v_inf, tau, target;
    drive(i, &v_inf, &tau);
    if (level == 0 && v_inf > VT_RISE) target = VT_RISE;
    else if (level == 1 && v_inf < VT_FALL) target = VT_FALL;
    else continue;
    double t = tau * log((nodes[i].v - v_inf) / (target - v_inf));
    if (t < next) next = t;
  }
  avr_cycle_timer_cancel(avr, on_crossing, NULL);
  if (isfinite(next)) {
    avr_cycle_count_t cycles = (avr_cycle_count_t)ceil(next * F_CPU);
    avr_cycle_timer_register(avr, cycles < 1 ? 1 : cycles, on_crossing, NULL);
  }
}

static avr_cycle_count_t on_crossing(avr_t *a, avr_cycle_count_t when, void *param) {
  (void)a; (void)when; (void)param;
  advance();
  reschedule();
  return 0;
}

static void on_reg(avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  intptr_t which = (intptr_t)param; /* 0 PORTD, 1 DDRD, 2 PORTB, 3 DDRB */
  advance();
  if (which == 0) port_d = value;
  else if (which == 1) ddr_d = value;
  else if (which == 2) port_b = value;
  else ddr_b = value;
  reschedule();
}

static void on_uart(avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq; (void)param;
  unsigned char ch = (unsigned char)value;
  fwrite(&ch, 1, 1, stdout);
  if (ch == '\n') {
    fflush(stdout);
    if (stamps) fprintf(stderr, "%.1f %ld\n", now_s() * 1e6, lines_out);
    lines_out++;
  }
}

static int set_pf(const char *list) {
  char *copy = strdup(list), *save = NULL, *tok = strtok_r(copy, ",", &save);
  int i = 0;
  for (; tok && i < N; tok = strtok_r(NULL, ",", &save), i++) {
    char *end;
    double pf = strtod(tok, &end);
    if (end == tok || pf <= 0) { free(copy); return -1; }
    nodes[i].c = pf * 1e-12;
  }
  free(copy);
  if (i == 1) for (int k = 1; k < N; k++) nodes[k].c = nodes[0].c; /* one value: every electrode */
  else if (i != N) return -1;
  return 0;
}

int main(int argc, char **argv) {
  const char *elf = NULL, *pf = "20";
  double seconds = 2.0;
  int from_stdin = 0;
  for (int k = 1; k < argc; k++) {
    if (!strcmp(argv[k], "--seconds") && k + 1 < argc) seconds = atof(argv[++k]);
    else if (!strcmp(argv[k], "--r-ohm") && k + 1 < argc) r_ohm = atof(argv[++k]);
    else if (!strcmp(argv[k], "--pf") && k + 1 < argc) pf = argv[++k];
    else if (!strcmp(argv[k], "--stamps")) stamps = 1;
    else if (!strcmp(argv[k], "--capacitances-from-stdin")) from_stdin = 1;
    else if (argv[k][0] != '-' && !elf) elf = argv[k];
    else { fprintf(stderr, "nano_sim: unknown argument %s\n", argv[k]); return 2; }
  }
  if (!elf || set_pf(pf) != 0 || r_ohm <= 0) {
    fprintf(stderr, "usage: nano_sim FIRMWARE.elf [--seconds S] [--r-ohm R] [--pf C|C1,...,C8] [--stamps] [--capacitances-from-stdin]\n");
    return 2;
  }
  elf_firmware_t fw;
  memset(&fw, 0, sizeof fw);
  /* simavr's loader reports what it loaded on stdout, where the UART's bytes go: kept off it */
  fflush(stdout);
  int saved = dup(1), devnull = open("/dev/null", O_WRONLY);
  dup2(devnull, 1);
  int bad = elf_read_firmware(elf, &fw) != 0;
  avr = bad ? NULL : avr_make_mcu_by_name("atmega328p");
  if (bad) { dup2(saved, 1); fprintf(stderr, "nano_sim: cannot read %s\n", elf); return 2; }
  if (!avr) { fprintf(stderr, "nano_sim: simavr has no atmega328p\n"); return 2; }
  avr_init(avr);
  avr->frequency = (uint32_t)F_CPU;
  avr->log = LOG_NONE;
  avr_load_firmware(avr, &fw);
  fflush(stdout);
  dup2(saved, 1);
  close(saved);
  close(devnull);
  /* INT0/INT1 (D2, D3) are not used as interrupts: simavr's level-triggered polling of them
     would cost most of the simulation's time */
  avr_extint_set_strict_lvl_trig(avr, 0, 0);
  avr_extint_set_strict_lvl_trig(avr, 1, 0);

  uint32_t flags = 0;
  avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~AVR_UART_FLAG_STDIO;
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), on_uart, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), IOPORT_IRQ_REG_PORT), on_reg, (void *)0);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), IOPORT_IRQ_DIRECTION_ALL), on_reg, (void *)1);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), IOPORT_IRQ_REG_PORT), on_reg, (void *)2);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), IOPORT_IRQ_DIRECTION_ALL), on_reg, (void *)3);
  for (int i = 0; i < N; i++)
    pin_irq[i] = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(RX_PORT[i]), RX_BIT[i]);

  if (from_stdin) fcntl(0, F_SETFL, fcntl(0, F_GETFL) | O_NONBLOCK);
  char buf[512];
  size_t have = 0;
  struct timespec t0;
  clock_gettime(CLOCK_MONOTONIC, &t0);
  avr_cycle_count_t end = (avr_cycle_count_t)(seconds * F_CPU), slice = (avr_cycle_count_t)(0.01 * F_CPU), mark = slice;
  for (;;) {
    int state = avr_run(avr);
    if (state == cpu_Done || state == cpu_Crashed) { fprintf(stderr, "nano_sim: the AVR stopped (%d)\n", state); return 1; }
    if (!from_stdin && avr->cycle >= end) break;
    if (from_stdin && avr->cycle >= mark) {
      mark += slice;
      ssize_t n = read(0, buf + have, sizeof buf - 1 - have);
      if (n == 0) break;
      if (n > 0) have += (size_t)n;
      buf[have] = 0;
      char *nl;
      while ((nl = strchr(buf, '\n'))) {
        *nl = 0;
        if (buf[0] == 'u') {
          avr_irq_t *rx = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
          for (char *h = buf + 1; h[0] && h[1]; h += 2) {
            char two[3] = {h[0], h[1], 0};
            avr_raise_irq(rx, (uint32_t)strtoul(two, NULL, 16));
          }
        } else {
          if (set_pf(buf) != 0) fprintf(stderr, "nano_sim: not 8 capacitances: %s\n", buf);
          advance();
          reschedule();
        }
        size_t used = (size_t)(nl + 1 - buf);
        memmove(buf, nl + 1, have - used + 1);
        have -= used;
      }
      if (have >= sizeof buf - 1) have = 0;
      /* paced to real time: sleep while the simulation is ahead */
      struct timespec t;
      clock_gettime(CLOCK_MONOTONIC, &t);
      double ahead = now_s() - ((t.tv_sec - t0.tv_sec) + (t.tv_nsec - t0.tv_nsec) / 1e9);
      if (ahead > 0.001) usleep((useconds_t)(ahead * 1e6));
    }
  }
  fflush(stdout);
  return 0;
}
