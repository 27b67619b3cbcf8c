/* 1 kHz system tick on Timer0 (CTC). */
#ifndef ARMCTL_CLOCK_H
#define ARMCTL_CLOCK_H
#include <stdint.h>

void clock_init(void);
uint32_t clock_ms(void);   /* ms since reset */
uint8_t clock_ticked(void); /* 1 once per elapsed ms (consumes it) */

#endif
