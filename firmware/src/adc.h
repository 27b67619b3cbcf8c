/* Monitor inputs ADC0-5 (PF0-PF5 = Mega A0-A5), AVCC reference, ADC clock F_CPU/128.
 * The ADC interrupt converts round-robin; each channel's result is the sum of 16
 * consecutive 10-bit conversions (oversampled to 12 bits), refreshed every ~10 ms. */
#ifndef ARMCTL_ADC_H
#define ARMCTL_ADC_H
#include <stdint.h>

void adc_init(void);
uint16_t adc_sum(uint8_t channel); /* latest 16-sample sum, 0..16368 */
int16_t adc_monitor_dkpa(uint8_t channel); /* that sum as monitor pressure (dkPa) */

#endif
