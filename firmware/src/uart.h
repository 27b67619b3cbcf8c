/* USART0 (the Mega's USB serial): interrupt-driven ring buffers both ways, 8N1. */
#ifndef ARMCTL_UART_H
#define ARMCTL_UART_H
#include <stdint.h>

void uart_init(void);
int16_t uart_getc(void); /* -1 when nothing is waiting */
void uart_putc(uint8_t byte); /* waits while the TX ring is full */
uint8_t uart_rx_waiting(void);

#endif
