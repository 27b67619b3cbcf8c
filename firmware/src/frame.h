/* Wire protocol v1 framing: A5 5A | LEN | SEQ | CMD | PAYLOAD | CRC-16/CCITT-FALSE (LE).
 * The receiver keeps the candidate frame and, on a bad length or CRC, drops ONE byte and
 * hunts again (exactly as armctl/wire/codec.py), so a frame behind garbage is found. */
#ifndef ARMCTL_FRAME_H
#define ARMCTL_FRAME_H
#include <stdint.h>

typedef void (*frame_handler)(uint8_t seq, uint8_t cmd, const uint8_t *payload, uint8_t len);
typedef void (*crc_fail_handler)(uint8_t seq, uint8_t cmd);

void frame_init(frame_handler on_frame, crc_fail_handler on_crc_fail);
void frame_reset(void);
void frame_push(uint8_t byte);
uint16_t frame_crc(const uint8_t *p, uint8_t n, uint16_t crc);
void frame_send(uint8_t seq, uint8_t cmd, const uint8_t *payload, uint8_t len);
/* The same frame written piece by piece: begin, exactly len payload bytes, end. */
void frame_begin(uint8_t seq, uint8_t cmd, uint8_t len);
void frame_put(uint8_t byte);
void frame_put16(uint16_t v);
void frame_end(void);

#endif
