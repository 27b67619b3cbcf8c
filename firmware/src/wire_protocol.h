/* Wire protocol v1: GENERATED from armctl/wire/protocol.py by
 *   python -m armctl.wire.cheader > firmware/src/wire_protocol.h
 * Do not edit; tests/test_firmware_header.py checks that it is current. */
#ifndef ARMCTL_WIRE_PROTOCOL_H
#define ARMCTL_WIRE_PROTOCOL_H

#define WP_SYNC0                         0xA5
#define WP_SYNC1                         0x5A

/* framing */
#define WP_MAJOR                         1
#define WP_MINOR                         0
#define WP_HEADER_LEN                    5
#define WP_CRC_LEN                       2
#define WP_OVERHEAD                      7
#define WP_MAX_PAYLOAD                   96
#define WP_MAX_CHANNELS                  16
#define WP_DKPA_PER_KPA                  10

/* commands */
#define WP_CMD_IDENTIFY                  0x01
#define WP_CMD_SET_ALL                   0x02
#define WP_CMD_SET_READ                  0x03
#define WP_CMD_READ                      0x04
#define WP_CMD_STATUS                    0x05
#define WP_CMD_VENT_ALL                  0x06
#define WP_CMD_HEARTBEAT                 0x07
#define WP_CMD_CONFIG                    0x08

/* replies */
#define WP_REPLY_BIT                     0x80
#define WP_ERROR                         0x7F
#define WP_READY                         0xC0

/* error codes */
#define WP_ERR_CRC                       0x01
#define WP_ERR_UNKNOWN_COMMAND           0x02
#define WP_ERR_BAD_LENGTH                0x03
#define WP_ERR_OUT_OF_RANGE              0x04
#define WP_ERR_WATCHDOG                  0x05
#define WP_ERR_BAD_VALUE                 0x06
#define WP_DETAIL_NONE                   0xFF

/* board flags */
#define WP_BF_WATCHDOG                   0x01
#define WP_BF_RESET                      0x02
#define WP_BF_FAULT                      0x04
#define WP_BF_VENTED                     0x08

/* channel flags */
#define WP_CF_OVERPRESSURE               0x01
#define WP_CF_STUCK                      0x02
#define WP_CF_NO_SUPPLY                  0x04
#define WP_CF_NO_MONITOR                 0x80

/* CONFIG range */
#define WP_WATCHDOG_MIN_MS               20
#define WP_WATCHDOG_MAX_MS               60000

/* payload length = A + B * n_channels (requests, then replies) */
#define WP_REQ_IDENTIFY_A                0
#define WP_REQ_IDENTIFY_B                0
#define WP_REQ_SET_ALL_A                 0
#define WP_REQ_SET_ALL_B                 2
#define WP_REQ_SET_READ_A                0
#define WP_REQ_SET_READ_B                2
#define WP_REQ_READ_A                    0
#define WP_REQ_READ_B                    0
#define WP_REQ_STATUS_A                  1
#define WP_REQ_STATUS_B                  0
#define WP_REQ_VENT_ALL_A                0
#define WP_REQ_VENT_ALL_B                0
#define WP_REQ_HEARTBEAT_A               0
#define WP_REQ_HEARTBEAT_B               0
#define WP_REQ_CONFIG_A                  2
#define WP_REQ_CONFIG_B                  0
#define WP_REP_IDENTIFY_A                10
#define WP_REP_IDENTIFY_B                2
#define WP_REP_READY_A                   10
#define WP_REP_READY_B                   2
#define WP_REP_SET_ALL_A                 1
#define WP_REP_SET_ALL_B                 0
#define WP_REP_SET_READ_A                1
#define WP_REP_SET_READ_B                3
#define WP_REP_READ_A                    1
#define WP_REP_READ_B                    5
#define WP_REP_STATUS_A                  11
#define WP_REP_STATUS_B                  1
#define WP_REP_VENT_ALL_A                1
#define WP_REP_VENT_ALL_B                0
#define WP_REP_HEARTBEAT_A               1
#define WP_REP_HEARTBEAT_B               0
#define WP_REP_CONFIG_A                  2
#define WP_REP_CONFIG_B                  0
#define WP_REP_ERROR_A                   3
#define WP_REP_ERROR_B                   0

#endif /* ARMCTL_WIRE_PROTOCOL_H */
