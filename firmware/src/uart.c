#include "uart.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/wdt.h>

#include "config.h"

/* U2X: UBRR = F_CPU / (8 baud) - 1, rounded. 115200 -> 16 (+2.1 %), 1000000 -> 1 (exact). */
#define UBRR_VALUE ((F_CPU + 4UL * BAUD) / (8UL * BAUD) - 1UL)

#define RX_SIZE 128 /* powers of two */
#define TX_SIZE 128

static volatile uint8_t rx_buf[RX_SIZE], tx_buf[TX_SIZE];
static volatile uint8_t rx_head, rx_tail, tx_head, tx_tail;

void uart_init(void) {
    UCSR0A = _BV(U2X0); /* before UBRR: simavr derives the rate when UBRR is written */
    UBRR0H = (uint8_t)(UBRR_VALUE >> 8);
    UBRR0L = (uint8_t)UBRR_VALUE;
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00); /* 8N1 */
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

ISR(USART0_RX_vect) {
    uint8_t b = UDR0;
    uint8_t next = (rx_head + 1) & (RX_SIZE - 1);
    if (next != rx_tail) { /* full: the byte is lost, as on an overrun */
        rx_buf[rx_head] = b;
        rx_head = next;
    }
}

ISR(USART0_UDRE_vect) {
    if (tx_head == tx_tail) {
        UCSR0B &= ~_BV(UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail = (tx_tail + 1) & (TX_SIZE - 1);
}

int16_t uart_getc(void) {
    if (rx_head == rx_tail) return -1;
    uint8_t b = rx_buf[rx_tail];
    rx_tail = (rx_tail + 1) & (RX_SIZE - 1);
    return b;
}

uint8_t uart_rx_waiting(void) { return rx_head != rx_tail; }

void uart_putc(uint8_t b) {
    uint8_t head = tx_head;
    uint8_t next = (head + 1) & (TX_SIZE - 1);
    while (next == tx_tail) wdt_reset(); /* full: the UDRE interrupt drains it */
    tx_buf[head] = b;
    tx_head = next;
    UCSR0B |= _BV(UDRIE0);
}
