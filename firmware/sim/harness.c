/* armctl-board-sim: the board firmware on a simulated ATmega2560 (libsimavr), with the
 * board's parts around it, served on a pty like `armctl emulate --pty`.
 *
 *   armctl-board-sim FIRMWARE.elf [--baud 115200] [--dac-log FILE] [--max-kpa 500]
 *       [--min-kpa 1] [--tau-s 0.15] [--dead-band-fs 0.002] [--hysteresis-fs 0.005]
 *       [--noise-kpa 0.2] [--input-v 5] [--seed 0] [--overpressure CH@S] [--stick CH@S]
 *       [--no-supply CH@S]   (faults of regulator CH, 1-based, from S simulated seconds)
 *
 * - UART0 <-> a pty whose path is the first line on stdout; bytes to the AVR are paced at
 *   the line rate (10 bits per byte).
 * - SPI + PB4/PB5/PB6 chip selects -> three MCP4922 models -> six regulator models, whose
 *   monitor voltages (through the board's 10/11 divider) feed ADC0-5 in millivolts.
 * - Simulated time is locked to the wall clock (never ahead of it).
 * - --dac-log FILE: one JSON line per DAC update {"t_s", "channel", "volts"}.
 * - SIGTERM/SIGINT: stop, print a JSON stats line on stderr, exit 0.
 * PB7 (the busy pin) is high while the firmware handles a frame: the stats give the
 * worst-case and mean cycles per frame, and the cycles the AVR spent asleep (idle). */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <pty.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <avr_adc.h>
#include <avr_ioport.h>
#include <avr_spi.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_irq.h>

#include "mcp4922.h"
#include "regulator.h"

#define N_CH 6
#define F_CPU 16000000ULL
#define PUMP_CYCLES 800 /* 50 us: pty service and the wall-clock lock */
#define DIVIDER (10.0 / 11.0)

static volatile sig_atomic_t stop_requested;
static avr_t *avr;
static int pty_master = -1, pty_slave = -1;
static struct timespec wall0;

static uint8_t rxq[8192]; /* host -> AVR */
static size_t rxq_head, rxq_len;
static uint8_t txq[8192]; /* AVR -> host */
static size_t txq_len;
static int uart_xoff;
static avr_irq_t *uart_in;
static avr_cycle_count_t cycles_per_byte;

static mcp4922_bus dacs;
static regulator regs[N_CH];
static FILE *dac_log;
static avr_irq_t *adc_in;
static uint64_t rng = 0x9E3779B97F4A7C15ULL;

static struct {
    uint64_t busy_start, busy_max, busy_sum, busy_count, sleep_cycles, dac_updates;
    uint64_t rx_bytes, tx_bytes;
    double max_lag_s;
} st;

static double sim_s(void) { return (double)avr->cycle / (double)F_CPU; }

static double wall_s(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)(t.tv_sec - wall0.tv_sec) + (double)(t.tv_nsec - wall0.tv_nsec) * 1e-9;
}

static double gauss(void) {
    /* xorshift64* and Box-Muller: repeatable noise for a given --seed */
    double u[2];
    for (int i = 0; i < 2; i++) {
        rng ^= rng >> 12;
        rng ^= rng << 25;
        rng ^= rng >> 27;
        u[i] = ((rng * 2685821657736338717ULL) >> 11) * (1.0 / 9007199254740992.0);
    }
    return sqrt(-2.0 * log(u[0] + 1e-300)) * cos(6.283185307179586 * u[1]);
}

/* -- UART <-> pty ------------------------------------------------------------------- */
static void uart_out_hook(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq, (void)param;
    if (txq_len < sizeof txq) txq[txq_len++] = (uint8_t)value;
    st.tx_bytes++;
}

static void uart_xon_hook(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq, (void)param;
    if (value) uart_xoff = 0;
}

static void uart_xoff_hook(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq, (void)param;
    uart_xoff = value != 0;
}

/* One byte onto the AVR's RX line per byte time while the host has sent some. */
static avr_cycle_count_t rx_pace(avr_t *a, avr_cycle_count_t when, void *param) {
    (void)a, (void)param;
    if (!rxq_len) return 0;
    if (!uart_xoff) {
        uint8_t b = rxq[rxq_head];
        rxq_head = (rxq_head + 1) % sizeof rxq;
        rxq_len--;
        avr_raise_irq(uart_in, b);
        st.rx_bytes++;
    }
    return rxq_len ? when + cycles_per_byte : 0;
}

static void pty_service(void) {
    if (txq_len) {
        ssize_t w = write(pty_master, txq, txq_len);
        if (w > 0) {
            memmove(txq, txq + w, txq_len - (size_t)w);
            txq_len -= (size_t)w;
        } else if (w < 0 && errno != EAGAIN) {
            txq_len = 0; /* nobody reading: the bytes are lost, as on a real line */
        }
    }
    uint8_t buf[512];
    for (;;) {
        size_t room = sizeof rxq - rxq_len;
        if (!room) break;
        ssize_t n = read(pty_master, buf, room < sizeof buf ? room : sizeof buf);
        if (n <= 0) break;
        int was_empty = rxq_len == 0;
        for (ssize_t i = 0; i < n; i++) rxq[(rxq_head + rxq_len++) % sizeof rxq] = buf[i];
        if (was_empty) avr_cycle_timer_register(avr, 1, rx_pace, NULL);
    }
}

/* Every 50 us of simulated time: serve the pty, then wait until the wall clock has caught
 * up with the simulation (woken early by host bytes, which are queued for their turn). */
static avr_cycle_count_t pump(avr_t *a, avr_cycle_count_t when, void *param) {
    (void)a, (void)param;
    pty_service();
    double ahead = sim_s() - wall_s();
    if (-ahead > st.max_lag_s) st.max_lag_s = -ahead;
    while (ahead > 0.0) {
        struct timespec ts = {0, (long)(ahead * 1e9)};
        struct pollfd pfd = {pty_master, POLLIN, 0};
        if (ppoll(&pfd, 1, &ts, NULL) > 0) pty_service();
        ahead = sim_s() - wall_s();
        if (stop_requested) break;
    }
    return when + PUMP_CYCLES;
}

/* A reset (the AVR watchdog) drops every cycle timer: re-arm ours after the core's hook. */
static void (*core_reset)(avr_t *a);
static uint64_t resets;

static void reset_hook(avr_t *a) {
    if (core_reset) core_reset(a);
    resets++;
    avr_cycle_timer_register(a, PUMP_CYCLES, pump, NULL);
    if (rxq_len) avr_cycle_timer_register(a, cycles_per_byte, rx_pace, NULL);
    uart_xoff = 0;
}

static void sleep_hook(avr_t *a, avr_cycle_count_t how_long) {
    (void)a;
    st.sleep_cycles += how_long; /* the wall-clock lock happens in pump() */
}

/* -- DACs, regulators, monitors ----------------------------------------------------- */
static void dac_update(void *ctx, int channel, double volts) {
    (void)ctx;
    double t = sim_s();
    if (channel < N_CH) regulator_command_volts(&regs[channel], volts, t);
    st.dac_updates++;
    if (dac_log) {
        fprintf(dac_log, "{\"t_s\": %.6f, \"channel\": %d, \"volts\": %.6f}\n", t, channel,
                volts);
        fflush(dac_log);
    }
}

static void cs_hook(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    mcp4922_cs(&dacs, (int)(intptr_t)param, (int)value);
}

static void spi_hook(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq, (void)param;
    mcp4922_byte(&dacs, (uint8_t)value);
}

static void busy_hook(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq, (void)param;
    if (value) {
        st.busy_start = avr->cycle;
    } else if (st.busy_start) {
        uint64_t d = avr->cycle - st.busy_start;
        if (d > st.busy_max) st.busy_max = d;
        st.busy_sum += d;
        st.busy_count++;
        st.busy_start = 0;
    }
}

static void adc_trigger_hook(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq, (void)param;
    union {
        avr_adc_mux_t mux;
        uint32_t v;
    } e = {.v = value};
    int ch = e.mux.src;
    if (e.mux.kind != ADC_MUX_SINGLE || ch >= N_CH) return;
    double v = regulator_monitor_volts(&regs[ch], sim_s(), gauss()) * DIVIDER;
    if (v < 0.0) v = 0.0;
    /* simavr converts mV x 1023 / VREF; the datasheet's ADC is Vin x 1024 / VREF */
    avr_raise_irq(adc_in + ch, (uint32_t)(v * 1000.0 * 1024.0 / 1023.0 + 0.5));
}

/* -- options ------------------------------------------------------------------------ */
/* simavr's messages go to stderr (stdout's first line is the pty path), errors only. */
static void logger(avr_t *a, const int level, const char *fmt, va_list ap) {
    (void)a;
    if (level > LOG_ERROR) return;
    vfprintf(stderr, fmt, ap);
}

static void on_signal(int sig) {
    (void)sig;
    stop_requested = 1;
}

static void die(const char *msg, const char *arg) {
    fprintf(stderr, "armctl-board-sim: error: %s%s\n", msg, arg ? arg : "");
    exit(2);
}

static double num(const char *flag, const char *text) {
    char *end;
    double v = strtod(text, &end);
    if (!*text || *end || !isfinite(v)) {
        fprintf(stderr, "armctl-board-sim: error: %s: %s is not a number\n", flag, text);
        exit(2);
    }
    return v;
}

/* CH[@S]: regulator CH (1-based) from S simulated seconds (default 0). */
static void fault_at(const char *flag, const char *text, double at[N_CH]) {
    char *end;
    long ch = strtol(text, &end, 10);
    if (end == text || ch < 1 || ch > N_CH || (*end && *end != '@')) {
        fprintf(stderr, "armctl-board-sim: error: %s: %s is not CH[@S] with CH 1..6\n", flag,
                text);
        exit(2);
    }
    at[ch - 1] = *end == '@' ? num(flag, end + 1) : 0.0;
}

int main(int argc, char **argv) {
    const char *elf = NULL, *log_path = NULL;
    double baud = 115200.0;
    regulator_params rp = {500.0, 1.0, 0.15, 0.002, 0.005, 0.2, 5.0};
    double db_fs = 0.002, hy_fs = 0.005;
    double over_at[N_CH], stick_at[N_CH], nosup_at[N_CH];
    for (int i = 0; i < N_CH; i++) over_at[i] = stick_at[i] = nosup_at[i] = -1.0;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        if (a[0] != '-') {
            elf = a;
            continue;
        }
        if (i + 1 >= argc) die("missing value for ", a);
        const char *v = argv[++i];
        if (!strcmp(a, "--baud")) baud = num(a, v);
        else if (!strcmp(a, "--dac-log")) log_path = v;
        else if (!strcmp(a, "--max-kpa")) rp.max_kpa = num(a, v);
        else if (!strcmp(a, "--min-kpa")) rp.min_kpa = num(a, v);
        else if (!strcmp(a, "--tau-s")) rp.tau_s = num(a, v);
        else if (!strcmp(a, "--dead-band-fs")) db_fs = num(a, v);
        else if (!strcmp(a, "--hysteresis-fs")) hy_fs = num(a, v);
        else if (!strcmp(a, "--noise-kpa")) rp.noise_kpa = num(a, v);
        else if (!strcmp(a, "--input-v")) rp.input_v = num(a, v);
        else if (!strcmp(a, "--seed")) rng ^= (uint64_t)num(a, v) * 0x2545F4914F6CDD1DULL;
        else if (!strcmp(a, "--overpressure")) fault_at(a, v, over_at);
        else if (!strcmp(a, "--stick")) fault_at(a, v, stick_at);
        else if (!strcmp(a, "--no-supply")) fault_at(a, v, nosup_at);
        else
            die("unknown option ", a);
    }
    if (!elf) die("usage: armctl-board-sim FIRMWARE.elf [options]", NULL);
    if (baud < 300 || rp.max_kpa <= 0 || rp.tau_s <= 0 || rp.input_v <= 0)
        die("--baud, --max-kpa, --tau-s and --input-v must be positive", NULL);
    rp.dead_band_kpa = db_fs * rp.max_kpa;
    rp.hysteresis_kpa = hy_fs * rp.max_kpa;

    avr_global_logger_set(logger);
    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (access(elf, R_OK) != 0 || elf_read_firmware(elf, &fw) != 0)
        die("cannot read firmware ", elf);
    avr = avr_make_mcu_by_name("atmega2560");
    if (!avr) die("simavr has no atmega2560 core", NULL);
    avr_init(avr);
    avr->log = LOG_ERROR;
    avr_load_firmware(avr, &fw);
    avr->frequency = F_CPU;
    avr->vcc = avr->avcc = avr->aref = 5000;
    avr->sleep = sleep_hook;
    core_reset = avr->reset;
    avr->reset = reset_hook;

    for (int i = 0; i < N_CH; i++) {
        regulator_init(&regs[i], &rp);
        if (over_at[i] >= 0.0) {
            regs[i].forced_kpa = rp.max_kpa * 1.05;
            regs[i].forced_at_s = over_at[i];
        }
        regs[i].stuck_at_s = stick_at[i];
        regs[i].no_supply_at_s = nosup_at[i];
    }
    mcp4922_init(&dacs, 5.0, dac_update, NULL);
    if (log_path && !(dac_log = fopen(log_path, "w"))) die("cannot write --dac-log ", log_path);

    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            uart_out_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                            uart_xon_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                            uart_xoff_hook, NULL);
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    cycles_per_byte = (avr_cycle_count_t)(10.0 * (double)F_CPU / baud + 0.5);

    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_SPI_GETIRQ(0), SPI_IRQ_OUTPUT),
                            spi_hook, NULL);
    for (int chip = 0; chip < MCP4922_CHIPS; chip++)
        avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 4 + chip),
                                cs_hook, (void *)(intptr_t)chip);
    dacs.selected = -1;
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 7), busy_hook,
                            NULL);
    adc_in = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_OUT_TRIGGER),
                            adc_trigger_hook, NULL);

    struct termios tio;
    if (openpty(&pty_master, &pty_slave, NULL, NULL, NULL) != 0) die("cannot open a pty", NULL);
    tcgetattr(pty_slave, &tio);
    cfmakeraw(&tio); /* no echo, no line discipline, before anyone opens it */
    tcsetattr(pty_slave, TCSANOW, &tio);
    fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);

    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);
    prctl(PR_SET_TIMERSLACK, 1UL); /* the 50 us lock needs fine sleeps */

    printf("%s\n", ttyname(pty_slave));
    fflush(stdout);

    clock_gettime(CLOCK_MONOTONIC, &wall0);
    avr_cycle_timer_register(avr, PUMP_CYCLES, pump, NULL);
    int state = cpu_Running;
    while (!stop_requested && state != cpu_Done && state != cpu_Crashed) state = avr_run(avr);

    double t = sim_s();
    fprintf(stderr,
            "{\"stopped\": true, \"state\": %d, \"sim_s\": %.6f, \"cycles\": %llu, "
            "\"sleep_cycles\": %llu, \"busy_max_cycles\": %llu, \"busy_mean_cycles\": %.1f, "
            "\"frames\": %llu, \"dac_updates\": %llu, \"rx_bytes\": %llu, \"tx_bytes\": %llu, "
            "\"max_lag_ms\": %.3f, \"resets\": %llu}\n",
            state, t, (unsigned long long)avr->cycle, (unsigned long long)st.sleep_cycles,
            (unsigned long long)st.busy_max,
            st.busy_count ? (double)st.busy_sum / (double)st.busy_count : 0.0,
            (unsigned long long)st.busy_count, (unsigned long long)st.dac_updates,
            (unsigned long long)st.rx_bytes, (unsigned long long)st.tx_bytes,
            st.max_lag_s * 1000.0, (unsigned long long)resets);
    if (dac_log) fclose(dac_log);
    close(pty_master);
    close(pty_slave);
    return (state == cpu_Crashed) ? 1 : 0;
}
