#include "clock.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "config.h"

static volatile uint32_t ms;
static volatile uint8_t pending;

void clock_init(void) {
    TCCR0A = _BV(WGM01);                /* CTC */
    OCR0A = (F_CPU / 64 / 1000) - 1;    /* 249: 1 kHz at 16 MHz */
    TIMSK0 = _BV(OCIE0A);
    TCCR0B = _BV(CS01) | _BV(CS00);     /* clk/64 */
}

ISR(TIMER0_COMPA_vect) {
    ms++;
    if (pending < 255) pending++;
}

uint32_t clock_ms(void) {
    uint32_t v;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { v = ms; }
    return v;
}

uint8_t clock_ticked(void) {
    uint8_t p;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
        p = pending;
        if (p) pending = p - 1;
    }
    return p != 0;
}
