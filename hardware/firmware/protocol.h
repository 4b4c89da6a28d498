/* The pendulum rig's serial protocol, device side: framing (COBS, zero-delimited), CRC-16/
 * CCITT-FALSE, and the message layouts of docs/hardware-protocol.md. Plain C99, integers only,
 * no allocation: it runs on a small microcontroller and, for its unit tests, on a PC. */
#ifndef RIG_PROTOCOL_H
#define RIG_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#define RIG_PROTOCOL_VERSION 1
#define RIG_HEADER_SIZE 7   /* type u8, seq u16, timestamp_us u32 */
#define RIG_MAX_PAYLOAD 64  /* header + fields + CRC of any message fit */
#define RIG_MAX_WIRE (RIG_MAX_PAYLOAD + RIG_MAX_PAYLOAD / 254 + 2) /* COBS overhead and the delimiter */

enum rig_type {
    RIG_HELLO = 0x01, RIG_INFO = 0x02, RIG_CONFIG = 0x03, RIG_ARM = 0x04, RIG_DISARM = 0x05,
    RIG_CMD = 0x06, RIG_STATE = 0x07, RIG_ZERO = 0x08, RIG_ESTOP = 0x09, RIG_CLEAR = 0x0A,
    RIG_PING = 0x0B, RIG_PONG = 0x0C, RIG_NACK = 0x0D, RIG_FAULT = 0x0E
};

/* Why a frame was rejected (negative results of rig_frame_decode), as hardware/protocol.py
 * names them. */
enum rig_error {
    RIG_ERR_COBS = -1, RIG_ERR_SHORT = -2, RIG_ERR_CRC = -3, RIG_ERR_UNKNOWN_TYPE = -4,
    RIG_ERR_LENGTH = -5, RIG_ERR_OVERLONG = -6
};

/* STATE status bits. */
#define RIG_STATUS_ARMED 0x01u
#define RIG_STATUS_WATCHDOG 0x02u
#define RIG_STATUS_ESTOP 0x04u
#define RIG_STATUS_FAULT 0x08u
#define RIG_STATUS_LIMITED 0x10u
#define RIG_STATUS_ZEROED 0x20u

/* NACK reasons. */
enum rig_nack {
    RIG_NACK_UNKNOWN_TYPE = 1, RIG_NACK_LENGTH = 2, RIG_NACK_NOT_ARMED = 3, RIG_NACK_ESTOP = 4,
    RIG_NACK_VALUE = 5, RIG_NACK_WATCHDOG = 6
};

uint16_t rig_crc16(const uint8_t *data, size_t length);
size_t rig_cobs_encode(const uint8_t *data, size_t length, uint8_t *out);
/* Returns the decoded length, or RIG_ERR_COBS. */
int rig_cobs_decode(const uint8_t *data, size_t length, uint8_t *out, size_t capacity);

/* payload (header + fields) -> COBS(payload + CRC LE) + 0x00 in out; returns its length. */
size_t rig_frame_encode(const uint8_t *payload, size_t length, uint8_t *out);
/* A frame without its delimiter -> payload (header + fields, CRC checked and removed); returns
 * the payload's length or a negative rig_error. The type and the fields' length are checked.
 * On RIG_ERR_LENGTH the CRC held, so the frame is its sender's (noise fails the CRC first): its
 * header is in payload, for the device to refuse its seq (NACK RIG_NACK_LENGTH). */
int rig_frame_decode(const uint8_t *wire, size_t length, uint8_t *payload);

/* The fields' size of a message type, or -1 for an unknown type. */
int rig_fields_size(uint8_t type);

/* Little-endian access. */
void rig_put16(uint8_t *at, uint16_t value);
void rig_put32(uint8_t *at, uint32_t value);
uint16_t rig_get16(const uint8_t *at);
uint32_t rig_get32(const uint8_t *at);

/* A zero-delimited receiver: feed bytes; a complete frame is handed out once its delimiter
 * arrives. Frames longer than any valid one are dropped and counted. */
typedef struct {
    uint8_t buffer[RIG_MAX_WIRE];
    size_t used;
    int overflowed;
    uint32_t rejected;
} rig_receiver;

void rig_receiver_init(rig_receiver *receiver);
/* Returns 1 with *frame and *length set when byte completes a non-empty frame, else 0. */
int rig_receiver_feed(rig_receiver *receiver, uint8_t byte, const uint8_t **frame, size_t *length);

#endif
