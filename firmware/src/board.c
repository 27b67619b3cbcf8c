#include "board.h"

#include <avr/io.h>
#include <avr/interrupt.h>
#include <string.h>

#include "adc.h"
#include "clock.h"
#include "config.h"
#include "dac.h"
#include "frame.h"
#include "safety.h"

static uint16_t setpoint[N_CHANNELS];
static uint8_t chflags[N_CHANNELS];
static uint16_t watchdog_ms;
static uint8_t reset_flag, tripped, armed, last_error;
static uint32_t last_rx;
static uint16_t crc_errors;
static uint8_t out[WP_MAX_PAYLOAD];

static const uint16_t full_scale[N_CHANNELS] = {
    FULL_SCALE_DKPA, FULL_SCALE_DKPA, FULL_SCALE_DKPA,
    FULL_SCALE_DKPA, FULL_SCALE_DKPA, FULL_SCALE_DKPA,
};

static inline void put16(uint8_t *p, uint16_t v) {
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}

/* DAC code = round(setpoint / full scale * 4095) (halves up), sp <= fs: a 16.16
 * fixed-point estimate corrected to the exact quotient, without a 32-bit division (a
 * library call of several hundred cycles on the AVR). */
static uint16_t dac_code(uint16_t sp, uint16_t fs) {
    static const uint16_t k = ((uint32_t)DAC_MAX_CODE << 16) / FULL_SCALE_DKPA;
    uint16_t c = (uint16_t)(((uint32_t)sp * k + 32768u) >> 16); /* 16 x 16 -> 32 bits */
    int32_t r = (int32_t)((uint32_t)sp * DAC_MAX_CODE + fs / 2) - (int32_t)((uint32_t)c * fs);
    while (r < 0) { c--; r += fs; }
    while (r >= (int32_t)fs) { c++; r -= fs; }
    return c;
}

static void apply(const uint16_t *sp) {
    for (uint8_t i = 0; i < N_CHANNELS; i++) {
        if (sp[i] == setpoint[i]) continue; /* its DAC already holds that code */
        setpoint[i] = sp[i];
        dac_set(i, dac_code(sp[i], full_scale[i]));
    }
}

static void vent(void) {
    static const uint16_t zero[N_CHANNELS];
    apply(zero);
}

void board_init(void) {
    memset(setpoint, 0, sizeof setpoint);
    memset(chflags, 0, sizeof chflags);
    watchdog_ms = WATCHDOG_DEFAULT_MS;
    reset_flag = 1;
    tripped = armed = 0;
    last_error = 0;
    crc_errors = 0;
    last_rx = clock_ms();
    safety_clear();
}

static uint8_t board_flags(void) {
    uint8_t f = 0, any_sp = 0, fault = 0;
    if (tripped) f |= WP_BF_WATCHDOG;
    if (reset_flag) f |= WP_BF_RESET;
    for (uint8_t i = 0; i < N_CHANNELS; i++) {
        fault |= chflags[i] & (WP_CF_OVERPRESSURE | WP_CF_STUCK | WP_CF_NO_SUPPLY);
        any_sp |= setpoint[i] != 0;
    }
    if (fault) f |= WP_BF_FAULT;
    if (!any_sp) f |= WP_BF_VENTED;
    return f;
}

static uint8_t identity(uint8_t *p) {
    p[0] = WP_MAJOR;
    p[1] = WP_MINOR;
    p[2] = N_CHANNELS;
    p[3] = 0;
    put16(p + 4, (uint16_t)BOARD_ID);
    put16(p + 6, (uint16_t)(BOARD_ID >> 16));
    put16(p + 8, watchdog_ms);
    for (uint8_t i = 0; i < N_CHANNELS; i++) put16(p + 10 + 2 * i, full_scale[i]);
    return 10 + 2 * N_CHANNELS;
}

void board_banner(void) { frame_send(0, WP_READY, out, identity(out)); }

void board_tick_ms(uint32_t now) {
    if (armed && !tripped && now - last_rx > watchdog_ms) {
        vent();
        tripped = 1;
    }
}

void board_tick_100hz(void) {
    int16_t mon[N_CHANNELS];
    for (uint8_t i = 0; i < N_CHANNELS; i++) mon[i] = adc_monitor_dkpa(i);
    safety_check(mon, setpoint, chflags);
#if OVERPRESSURE_TRIP
    for (uint8_t i = 0; i < N_CHANNELS; i++)
        if (chflags[i] & WP_CF_OVERPRESSURE) {
            vent();
            break;
        }
#endif
}

static void error(uint8_t seq, uint8_t cmd, uint8_t code, uint8_t detail) {
    last_error = code;
    uint8_t p[3] = {cmd, code, detail};
    frame_send(seq, WP_ERROR, p, 3);
}

void board_on_crc_fail(uint8_t seq, uint8_t cmd) {
    if (crc_errors != 0xFFFF) crc_errors++;
    uint8_t p[3] = {cmd, WP_ERR_CRC, 0};
    frame_send(seq, WP_ERROR, p, 3);
}

static int16_t request_length(uint8_t cmd) {
    switch (cmd) {
    case WP_CMD_IDENTIFY: return WP_REQ_IDENTIFY_A + WP_REQ_IDENTIFY_B * N_CHANNELS;
    case WP_CMD_SET_ALL: return WP_REQ_SET_ALL_A + WP_REQ_SET_ALL_B * N_CHANNELS;
    case WP_CMD_SET_READ: return WP_REQ_SET_READ_A + WP_REQ_SET_READ_B * N_CHANNELS;
    case WP_CMD_READ: return WP_REQ_READ_A + WP_REQ_READ_B * N_CHANNELS;
    case WP_CMD_STATUS: return WP_REQ_STATUS_A + WP_REQ_STATUS_B * N_CHANNELS;
    case WP_CMD_VENT_ALL: return WP_REQ_VENT_ALL_A + WP_REQ_VENT_ALL_B * N_CHANNELS;
    case WP_CMD_HEARTBEAT: return WP_REQ_HEARTBEAT_A + WP_REQ_HEARTBEAT_B * N_CHANNELS;
    case WP_CMD_CONFIG: return WP_REQ_CONFIG_A + WP_REQ_CONFIG_B * N_CHANNELS;
    default: return -1;
    }
}

/* READ: monitor readings, channel flags and setpoints, 5 bytes per channel. */
static uint8_t readings(uint8_t *p) {
    uint8_t k = 1;
    for (uint8_t i = 0; i < N_CHANNELS; i++) {
        put16(p + k, (uint16_t)adc_monitor_dkpa(i));
        p[k + 2] = chflags[i];
        put16(p + k + 3, setpoint[i]);
        k += 5;
    }
    return k;
}

void board_on_frame(uint8_t seq, uint8_t cmd, const uint8_t *p, uint8_t len) {
    PORTB |= _BV(PB7); /* busy (the harness counts these cycles) */
    uint32_t now = clock_ms();
    board_tick_ms(now);
    last_rx = now;
    armed = 1;
    int16_t want = request_length(cmd);
    uint8_t rid = cmd | WP_REPLY_BIT, n = 0;
    if (want < 0) {
        error(seq, cmd, WP_ERR_UNKNOWN_COMMAND, WP_DETAIL_NONE);
        goto done;
    }
    if (len != want) {
        error(seq, cmd, WP_ERR_BAD_LENGTH, (uint8_t)want);
        goto done;
    }
    switch (cmd) {
    case WP_CMD_SET_ALL:
    case WP_CMD_SET_READ: {
        uint16_t sp[N_CHANNELS];
        for (uint8_t i = 0; i < N_CHANNELS; i++) {
            sp[i] = p[2 * i] | ((uint16_t)p[2 * i + 1] << 8);
            if (sp[i] > full_scale[i]) { /* rejected whole, never clamped */
                error(seq, cmd, WP_ERR_OUT_OF_RANGE, i);
                goto done;
            }
        }
        if (tripped) {
            error(seq, cmd, WP_ERR_WATCHDOG, WP_DETAIL_NONE);
            goto done;
        }
        uint8_t any = 0;
        for (uint8_t i = 0; i < N_CHANNELS; i++) any |= sp[i] != 0;
        /* The reply streams out while it is computed: flags as after applying, then the
         * readings sampled before applying; the DAC codes are computed while the UART
         * sends it, so its last byte leaves after they are applied (a SET_READ reply takes
         * over 4000 cycles on the wire even at 1 Mbaud; applying all six about 2000). */
        uint8_t flags = (board_flags() & ~WP_BF_VENTED) | (any ? 0 : WP_BF_VENTED);
        if (cmd == WP_CMD_SET_ALL) {
            frame_send(seq, rid, &flags, 1);
        } else {
            frame_begin(seq, rid, WP_REP_SET_READ_A + WP_REP_SET_READ_B * N_CHANNELS);
            frame_put(flags);
            for (uint8_t i = 0; i < N_CHANNELS; i++) {
                frame_put16((uint16_t)adc_monitor_dkpa(i));
                frame_put(chflags[i]);
            }
            frame_end();
        }
        apply(sp);
        goto done;
    }
    case WP_CMD_READ:
        n = readings(out);
        out[0] = board_flags();
        break;
    case WP_CMD_IDENTIFY:
        n = identity(out);
        break;
    case WP_CMD_STATUS:
        out[0] = board_flags();
        put16(out + 1, (uint16_t)now);
        put16(out + 3, (uint16_t)(now >> 16));
        put16(out + 5, watchdog_ms);
        put16(out + 7, crc_errors);
        out[9] = last_error;
        out[10] = 0;
        memcpy(out + 11, chflags, N_CHANNELS);
        n = 11 + N_CHANNELS;
        if (p[0] & 0x01) {
            tripped = 0;
            reset_flag = 0;
        }
        break;
    case WP_CMD_VENT_ALL:
        vent();
        out[0] = board_flags();
        n = 1;
        break;
    case WP_CMD_HEARTBEAT:
#if HANG_TEST
        cli();
        for (;;) {} /* hung: only the hardware watchdog gets the board back */
#endif
        out[0] = board_flags();
        n = 1;
        break;
    default: { /* WP_CMD_CONFIG */
        uint16_t wd = p[0] | ((uint16_t)p[1] << 8);
        if (wd < WP_WATCHDOG_MIN_MS || wd > WP_WATCHDOG_MAX_MS) {
            error(seq, cmd, WP_ERR_BAD_VALUE, 0);
            goto done;
        }
        watchdog_ms = wd;
        put16(out, wd);
        n = 2;
    }
    }
    frame_send(seq, rid, out, n);
done:
    PORTB &= ~_BV(PB7);
}
