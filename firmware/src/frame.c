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

/* Streaming writer: bytes go to the UART as they are produced, so the reply's first
 * bytes are on the wire while the rest is computed. */
static uint16_t tx_crc;

void frame_begin(uint8_t seq, uint8_t cmd, uint8_t len) {
    uart_putc(WP_SYNC0);
    uart_putc(WP_SYNC1);
    tx_crc = 0xFFFF;
    frame_put(len);
    frame_put(seq);
    frame_put(cmd);
}

void frame_put(uint8_t b) {
    tx_crc = _crc_xmodem_update(tx_crc, b);
    uart_putc(b);
}

void frame_put16(uint16_t v) {
    frame_put((uint8_t)v);
    frame_put((uint8_t)(v >> 8));
}

void frame_end(void) {
    uint16_t crc = tx_crc;
    uart_putc((uint8_t)crc);
    uart_putc((uint8_t)(crc >> 8));
}

void frame_send(uint8_t seq, uint8_t cmd, const uint8_t *payload, uint8_t len) {
    frame_begin(seq, cmd, len);
    while (len--) frame_put(*payload++);
    frame_end();
}
