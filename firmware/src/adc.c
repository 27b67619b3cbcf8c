#include "adc.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "config.h"

#define SUM_MAX (1024UL * ADC_OVERSAMPLE) /* the datasheet: ADC = Vin x 1024 / VREF */
/* dkPa = sum * GAIN_Q16 / 65536 - OFFSET, from
 * V = sum / SUM_MAX * ADC_INPUT_FS_MV, p = (V - V_MIN) / V_SPAN * FULL_SCALE. */
#define GAIN_Q16 \
    ((int32_t)((65536.0 * ADC_INPUT_FS_MV * FULL_SCALE_DKPA) / ((double)SUM_MAX * MON_V_SPAN_MV) + 0.5))
#define OFFSET_Q16 \
    ((int32_t)((65536.0 * MON_V_MIN_MV * FULL_SCALE_DKPA) / MON_V_SPAN_MV + 0.5))

static volatile uint16_t sums[N_CHANNELS];
static volatile int16_t dkpa[N_CHANNELS]; /* converted once per new sum, in the ISR */
static uint16_t acc;
static uint8_t count, chan;

static int16_t to_dkpa(uint16_t sum) {
    /* + half an LSB per sample: each conversion truncates */
    int32_t q = (int32_t)(sum + ADC_OVERSAMPLE / 2) * GAIN_Q16 - OFFSET_Q16 + 32768;
    return (int16_t)(q >> 16); /* -1250 .. 5625 dkPa: no clamping needed */
}

void adc_init(void) {
    DIDR0 = 0x3F;                        /* digital input buffers off on ADC0-5 */
    ADMUX = _BV(REFS0);                  /* AVCC, channel 0 */
    ADCSRB = 0;
    ADCSRA = _BV(ADEN) | _BV(ADIE) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0);
    ADCSRA |= _BV(ADSC);
}

ISR(ADC_vect) {
    acc += ADC;
    if (++count == ADC_OVERSAMPLE) {
        sums[chan] = acc;
        dkpa[chan] = to_dkpa(acc);
        acc = 0;
        count = 0;
        chan = (chan + 1 == N_CHANNELS) ? 0 : chan + 1;
        ADMUX = _BV(REFS0) | chan;
    }
    ADCSRA |= _BV(ADSC); /* single conversions: a new channel settles before sampling */
}

uint16_t adc_sum(uint8_t channel) {
    uint16_t v;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { v = sums[channel]; }
    return v;
}

int16_t adc_monitor_dkpa(uint8_t channel) {
    if (!(MONITOR_MASK & (1u << channel))) return 0;
    int16_t v;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { v = dkpa[channel]; }
    return v;
}
