/* armctl reference board firmware: wire protocol v1 on an Arduino Mega 2560
 * (ATmega2560, 16 MHz). docs/board.md describes the hardware, docs/wire-protocol.md the
 * protocol. Order at power-up and at every reset: DACs to 0 V first, then the rest. */
#include <avr/io.h>
#include <avr/fuse.h>
#include <avr/interrupt.h>
#include <avr/sleep.h>

#include "adc.h"
#include "board.h"
#include "clock.h"
#include "config.h"
#include "dac.h"
#include "frame.h"
#include "safety.h"
#include "uart.h"

/* Fuses for an ISP programmer (the bootloader cannot change them): the Mega 2560's stock
 * values, which include brown-out detection at 2.7 V (extended fuse 0xFD). */
FUSES = {.low = 0xFF, .high = 0xD8, .extended = 0xFD};

int main(void) {
    dac_init_zero(); /* every output at 0 V before anything else */
    board_init();
    frame_init(board_on_frame, board_on_crc_fail);
    adc_init();
    clock_init();
    uart_init();
    set_sleep_mode(SLEEP_MODE_IDLE);
    sei();
    safety_hw_watchdog_start();
    board_banner();
    uint8_t tick = 0;
    for (;;) {
        safety_hw_watchdog_feed();
        int16_t c;
        while ((c = uart_getc()) >= 0) frame_push((uint8_t)c);
        while (clock_ticked()) {
            board_tick_ms(clock_ms());
            if (++tick == 10) {
                tick = 0;
                board_tick_100hz();
            }
        }
        cli();
        if (!uart_rx_waiting()) { /* sleep until the next interrupt (byte, tick, ADC) */
            sleep_enable();
            sei();
            sleep_cpu();
            sleep_disable();
        }
        sei();
    }
}
