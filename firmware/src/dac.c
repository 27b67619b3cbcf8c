#include "dac.h"

#include <avr/interrupt.h>
#include <avr/io.h>

#include "config.h"

#define CS_MASK (_BV(PB4) | _BV(PB5) | _BV(PB6))
/* MCP4922 command word: bit 15 A/B, 14 BUF (0), 13 GA (1 = 1x gain), 12 SHDN (1 = on). */
#define DAC_WORD(ch, code) ((((ch) & 1) ? 0x8000u : 0) | 0x3000u | ((code) & 0x0FFFu))

static uint16_t word_[N_CHANNELS];
static volatile uint8_t dirty; /* channels whose latest code is not yet sent */
static volatile int8_t busy = -1; /* channel being sent, -1 idle */
static volatile uint8_t phase;  /* 0: high byte on the wire, 1: low byte */
static uint16_t cur;            /* the word on the wire */

_Static_assert(N_CHANNELS == 6, "three MCP4922, two outputs each");
static const uint8_t cs_bit[N_CHANNELS] = {
    _BV(PB4), _BV(PB4), _BV(PB5), _BV(PB5), _BV(PB6), _BV(PB6),
};
static inline void cs_low(uint8_t ch) { PORTB &= ~cs_bit[ch]; }
static inline void cs_high(void) { PORTB |= CS_MASK; }

void dac_init_zero(void) {
    PORTB |= CS_MASK | _BV(PB0);                        /* CS idle high, SS high */
    DDRB |= CS_MASK | _BV(PB0) | _BV(PB1) | _BV(PB2) | _BV(PB7); /* SS, SCK, MOSI, busy LED */
    SPCR = _BV(SPE) | _BV(MSTR);                        /* mode 0, F_CPU/4 ... */
    SPSR = _BV(SPI2X);                                  /* ... x2 = 8 MHz */
    for (uint8_t ch = 0; ch < N_CHANNELS; ch++) {
        uint16_t w = DAC_WORD(ch, 0);
        word_[ch] = w;
        cs_low(ch);
        SPDR = w >> 8;
        while (!(SPSR & _BV(SPIF))) {}
        SPDR = w & 0xFF;
        while (!(SPSR & _BV(SPIF))) {}
        cs_high();
    }
    SPCR |= _BV(SPIE); /* from now on the interrupt sends the queued codes */
}

static void start_next(void) {
    uint8_t d = dirty;
    if (!d) {
        busy = -1;
        return;
    }
    uint8_t ch = 0;
    while (!(d & 1)) {
        d >>= 1;
        ch++;
    }
    dirty &= ~_BV(ch);
    busy = ch;
    phase = 0;
    cur = word_[ch];
    cs_low(ch);
    SPDR = cur >> 8;
}

ISR(SPI_STC_vect) {
    if (busy < 0) return;
    if (phase == 0) {
        phase = 1;
        SPDR = cur & 0xFF;
        return;
    }
    cs_high(); /* latches (LDAC low) */
    start_next();
}

void dac_set(uint8_t channel, uint16_t code) {
    uint16_t w = DAC_WORD(channel, code);
    if (word_[channel] == w) return; /* sent, on the wire or queued already */
    uint8_t sreg = SREG;
    cli();
    word_[channel] = w;
    dirty |= _BV(channel);
    if (busy < 0) start_next();
    SREG = sreg;
}

uint8_t dac_idle(void) { return busy < 0 && !dirty; }
