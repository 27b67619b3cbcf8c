/* Board configuration: the rig this firmware drives. Build options (make VAR=...) override
 * the #ifndef values. The protocol's numbers are in wire_protocol.h (generated). */
#ifndef ARMCTL_CONFIG_H
#define ARMCTL_CONFIG_H

#include "wire_protocol.h"

#ifndef F_CPU
#define F_CPU 16000000UL
#endif
#ifndef BAUD
#define BAUD 115200UL /* make BAUD=1000000 for the 1 kHz build (U2X, UBRR 1, exact) */
#endif

#define FW_VERSION_MAJOR 1
#define FW_VERSION_MINOR 0
#define BOARD_ID 0x31464D41UL /* "AMF1" little-endian: the reference firmware */

#define N_CHANNELS 6
/* Full scale of each channel's regulator in dkPa (ITV0030: 500.0 kPa) and the lowest
 * settable pressure (below it the regulator vents; informs the health checks only). */
#ifndef FULL_SCALE_DKPA
#define FULL_SCALE_DKPA 5000 /* make EXTRA=-DFULL_SCALE_DKPA=9000 for ITV0050s */
#endif
#define MIN_SET_DKPA 10
#define DAC_MAX_CODE 4095 /* 12-bit MCP4922 */

/* Monitor inputs: regulator monitor 1-5 V for 0-100 % F.S., through a 1k/10k divider
 * (x 10/11) into ADC0-5 with AVCC = 5.00 V as reference: 5.5 V at the terminal is full
 * scale of the ADC. 16 samples of 10 bits are summed (oversampled to 12 bits). */
#define MON_V_MIN_MV 1000
#define MON_V_SPAN_MV 4000
#define ADC_INPUT_FS_MV 5500
#define ADC_OVERSAMPLE 16
#define MONITOR_MASK 0x3F /* channels with a monitor fitted (bit per channel) */

/* Protocol watchdog default (ms) and the health checks (docs/wire-protocol.md sec. 4). */
#define WATCHDOG_DEFAULT_MS 500
#define FAULT_TOL_DKPA (FULL_SCALE_DKPA / 50) /* 2 % of full scale */
#define FAULT_HOLD_TICKS 100                  /* 1 s at the 100 Hz check rate */
#define OVER_FS_DKPA (FULL_SCALE_DKPA + FULL_SCALE_DKPA / 50) /* 102 % F.S. */

/* Over-pressure trip: vent every channel while any channel reads OVERPRESSURE. */
#ifndef OVERPRESSURE_TRIP
#define OVERPRESSURE_TRIP 1
#endif

/* Test build only (make hang): stop serving on the first HEARTBEAT, with interrupts off,
 * so that the AVR hardware watchdog must reset the board. Never flash this build. */
#ifndef HANG_TEST
#define HANG_TEST 0
#endif

#endif
