#include "frame.h"

#include <string.h>
#include <util/crc16.h>

#include "config.h"
#include "uart.h"

#define BUF_LEN (WP_OVERHEAD + WP_MAX_PAYLOAD)

static uint8_t buf[BUF_LEN];
static uint8_t have;
static frame_handler handle;
static crc_fail_handler nak;

void frame_init(frame_handler on_frame, crc_fail_handler on_crc_fail) {
    handle = on_frame;
    nak = on_crc_fail;
    have = 0;
}

void frame_reset(void) { have = 0; }

uint16_t frame_crc(const uint8_t *p, uint8_t n, uint16_t crc) {
    while (n--) crc = _crc_xmodem_update(crc, *p++); /* poly 0x1021, MSB first */
    return crc;
}

static void drop(uint8_t k) {
    have -= k;
    memmove(buf, buf + k, have);
}

/* Scan the buffer until it holds only the start of a possible frame. */
static void scan(void) {
    for (;;) {
        if (have == 0) return;
        if (buf[0] != WP_SYNC0) { drop(1); continue; }
        if (have < 2) return;
        if (buf[1] != WP_SYNC1) { drop(1); continue; }
        if (have < WP_HEADER_LEN) return;
        uint8_t len = buf[2];
        if (len > WP_MAX_PAYLOAD) { drop(1); continue; }
        uint8_t total = WP_OVERHEAD + len;
        if (have < total) return;
        uint16_t got = buf[total - 2] | ((uint16_t)buf[total - 1] << 8);
        if (frame_crc(buf + 2, 3 + len, 0xFFFF) != got) {
            nak(buf[3], buf[4]);
            drop(1);
            continue;
        }
        handle(buf[3], buf[4], buf + WP_HEADER_LEN, len);
        drop(total);
    }
}

void frame_push(uint8_t byte) {
    buf[have++] = byte; /* scan() leaves at most BUF_LEN - 1 bytes */
    scan();
}

void frame_send(uint8_t seq, uint8_t cmd, const uint8_t *payload, uint8_t len) {
    uint8_t head[WP_HEADER_LEN] = {WP_SYNC0, WP_SYNC1, len, seq, cmd};
    uint16_t crc = frame_crc(head + 2, 3, 0xFFFF);
    crc = frame_crc(payload, len, crc);
    uint8_t tail[2] = {(uint8_t)crc, (uint8_t)(crc >> 8)};
    uart_write(head, WP_HEADER_LEN);
    uart_write(payload, len);
    uart_write(tail, 2);
}
