#include "safety.h"

#include <avr/io.h>
#include <avr/wdt.h>

static uint8_t mcusr_at_boot __attribute__((section(".noinit")));

/* Runs before main and before .data/.bss are set up: after a watchdog reset the watchdog
 * stays enabled (WDRF set) and would reset the board again during start-up. */
void safety_boot(void) __attribute__((naked, used, section(".init3")));
void safety_boot(void) {
    mcusr_at_boot = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

void safety_hw_watchdog_start(void) { wdt_enable(WDTO_250MS); }
void safety_hw_watchdog_feed(void) { wdt_reset(); }
uint8_t safety_reset_cause(void) { return mcusr_at_boot; }

/* An error episode per channel: when |monitor - setpoint| > tol began (ticks since, 0 =
 * none) and the monitor reading then. */
static uint8_t since[N_CHANNELS];
static int16_t at_start[N_CHANNELS];

void safety_clear(void) {
    for (uint8_t i = 0; i < N_CHANNELS; i++) since[i] = 0;
}

void safety_check(const int16_t mon[N_CHANNELS], const uint16_t sp_in[N_CHANNELS],
                  uint8_t flags[N_CHANNELS]) {
    for (uint8_t i = 0; i < N_CHANNELS; i++) {
        uint8_t f = 0;
        if (!(MONITOR_MASK & (1u << i))) {
            flags[i] = WP_CF_NO_MONITOR;
            continue;
        }
        int16_t m = mon[i];
        int16_t sp = sp_in[i] < MIN_SET_DKPA ? 0 : (int16_t)sp_in[i];
        int16_t err = m - sp;
        uint8_t bad = err > FAULT_TOL_DKPA || err < -FAULT_TOL_DKPA;
        if (!bad) {
            since[i] = 0;
        } else if (!since[i]) {
            since[i] = 1;
            at_start[i] = m;
        } else if (since[i] <= FAULT_HOLD_TICKS) {
            since[i]++;
        }
        uint8_t held = bad && since[i] > FAULT_HOLD_TICKS;
        int16_t drift = m - at_start[i];
        uint8_t no_supply = held && sp > FAULT_TOL_DKPA && m < FAULT_TOL_DKPA;
        if (no_supply) f |= WP_CF_NO_SUPPLY;
        if (held && !no_supply && drift <= FAULT_TOL_DKPA && drift >= -FAULT_TOL_DKPA)
            f |= WP_CF_STUCK;
        if (m > OVER_FS_DKPA || (held && err > 0 && drift > FAULT_TOL_DKPA))
            f |= WP_CF_OVERPRESSURE;
        flags[i] = f;
    }
}
