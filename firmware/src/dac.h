/* Three MCP4922 dual 12-bit DACs on the hardware SPI (mode 0,0, F_CPU/2), one chip select
 * each (PB4, PB5, PB6 = Mega D10, D11, D12; LDAC tied low: the output latches when CS
 * rises). Channel c is chip c/2, output A (c even) or B (c odd). */
#ifndef ARMCTL_DAC_H
#define ARMCTL_DAC_H
#include <stdint.h>

void dac_init_zero(void); /* first thing at boot: every output to 0 V (polled SPI) */
void dac_set(uint8_t channel, uint16_t code); /* queued; sent by the SPI interrupt */
uint8_t dac_idle(void);

#endif
