/* The board's protocol logic (wire protocol v1), the C twin of armctl/sim/board.py. */
#ifndef ARMCTL_BOARD_H
#define ARMCTL_BOARD_H
#include <stdint.h>

void board_init(void);  /* power-on state: vented, RESET set, watchdog disarmed */
void board_banner(void); /* the READY frame (SEQ 0) */
void board_tick_ms(uint32_t now_ms);    /* host watchdog */
void board_tick_100hz(void);            /* health checks, over-pressure trip */
void board_on_frame(uint8_t seq, uint8_t cmd, const uint8_t *p, uint8_t len);
void board_on_crc_fail(uint8_t seq, uint8_t cmd);

#endif
