/* Safety: the AVR hardware watchdog, and the board's health checks on the monitor
 * readings (channel flags, docs/wire-protocol.md section 4), evaluated at 100 Hz. */
#ifndef ARMCTL_SAFETY_H
#define ARMCTL_SAFETY_H
#include <stdint.h>

#include "config.h"

void safety_hw_watchdog_start(void); /* 250 ms; main loop feeds it */
void safety_hw_watchdog_feed(void);
uint8_t safety_reset_cause(void);    /* MCUSR as found at boot (WDRF, BORF, EXTRF, PORF) */

/* One 100 Hz health check: monitor readings and setpoints (dkPa) in, channel flags out. */
void safety_check(const int16_t mon[N_CHANNELS], const uint16_t sp[N_CHANNELS],
                  uint8_t flags[N_CHANNELS]);
void safety_clear(void); /* forget the error episodes (reset) */

#endif
