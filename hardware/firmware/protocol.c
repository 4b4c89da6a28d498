/* Framing and message layouts of the rig's protocol (see protocol.h). */
#include "protocol.h"

#include <string.h>

uint16_t rig_crc16(const uint8_t *data, size_t length) {
    uint16_t crc = 0xFFFFu;
    for (size_t i = 0; i < length; ++i) {
        crc ^= (uint16_t)(data[i] << 8);
        for (int bit = 0; bit < 8; ++bit)
            crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
    }
    return crc;
}

size_t rig_cobs_encode(const uint8_t *data, size_t length, uint8_t *out) {
    size_t code_at = 0, written = 1;
    uint8_t code = 1;
    for (size_t i = 0; i < length; ++i) {
        if (data[i]) {
            out[written++] = data[i];
            ++code;
        }
        if (!data[i] || code == 0xFF) {
            out[code_at] = code;
            code = 1;
            if (!data[i] || i + 1 < length) {
                code_at = written++;
            } else {
                return written; /* a full block ends the data: no empty block after it */
            }
        }
    }
    out[code_at] = code;
    return written;
}

int rig_cobs_decode(const uint8_t *data, size_t length, uint8_t *out, size_t capacity) {
    size_t index = 0, written = 0;
    while (index < length) {
        uint8_t code = data[index];
        if (code == 0 || index + code > length) return RIG_ERR_COBS;
        for (size_t i = index + 1; i < index + code; ++i) {
            if (data[i] == 0 || written >= capacity) return RIG_ERR_COBS;
            out[written++] = data[i];
        }
        index += code;
        if (code < 0xFF && index < length) {
            if (written >= capacity) return RIG_ERR_COBS;
            out[written++] = 0;
        }
    }
    return (int)written;
}

void rig_put16(uint8_t *at, uint16_t value) {
    at[0] = (uint8_t)value;
    at[1] = (uint8_t)(value >> 8);
}

void rig_put32(uint8_t *at, uint32_t value) {
    for (int i = 0; i < 4; ++i) at[i] = (uint8_t)(value >> (8 * i));
}

uint16_t rig_get16(const uint8_t *at) { return (uint16_t)(at[0] | (at[1] << 8)); }

uint32_t rig_get32(const uint8_t *at) {
    return (uint32_t)at[0] | ((uint32_t)at[1] << 8) | ((uint32_t)at[2] << 16) | ((uint32_t)at[3] << 24);
}

int rig_fields_size(uint8_t type) {
    switch (type) {
    case RIG_HELLO: return 2;
    case RIG_INFO: return 21;
    case RIG_CONFIG: return 8;
    case RIG_ARM: case RIG_DISARM: case RIG_ZERO: case RIG_ESTOP: case RIG_CLEAR: return 0;
    case RIG_CMD: return 2;
    case RIG_STATE: return 16;
    case RIG_PING: case RIG_PONG: return 4;
    case RIG_NACK: return 3;
    case RIG_FAULT: return 1;
    default: return -1;
    }
}

size_t rig_frame_encode(const uint8_t *payload, size_t length, uint8_t *out) {
    uint8_t raw[RIG_MAX_PAYLOAD];
    memcpy(raw, payload, length);
    rig_put16(raw + length, rig_crc16(payload, length));
    size_t written = rig_cobs_encode(raw, length + 2, out);
    out[written++] = 0;
    return written;
}

int rig_frame_decode(const uint8_t *wire, size_t length, uint8_t *payload) {
    uint8_t raw[RIG_MAX_PAYLOAD];
    if (length > RIG_MAX_WIRE) return RIG_ERR_OVERLONG;
    int size = rig_cobs_decode(wire, length, raw, sizeof raw);
    if (size < 0) return size;
    if (size < RIG_HEADER_SIZE + 2) return RIG_ERR_SHORT;
    size -= 2;
    if (rig_crc16(raw, (size_t)size) != rig_get16(raw + size)) return RIG_ERR_CRC;
    int fields = rig_fields_size(raw[0]);
    if (fields < 0) return RIG_ERR_UNKNOWN_TYPE;
    if (size != RIG_HEADER_SIZE + fields) { /* the CRC holds: the sender's frame, so its header is given back */
        memcpy(payload, raw, RIG_HEADER_SIZE);
        return RIG_ERR_LENGTH;
    }
    memcpy(payload, raw, (size_t)size);
    return size;
}

void rig_receiver_init(rig_receiver *receiver) { memset(receiver, 0, sizeof *receiver); }

int rig_receiver_feed(rig_receiver *receiver, uint8_t byte, const uint8_t **frame, size_t *length) {
    if (byte != 0) {
        if (receiver->used < sizeof receiver->buffer) receiver->buffer[receiver->used++] = byte;
        else receiver->overflowed = 1;
        return 0;
    }
    int complete = receiver->used > 0 && !receiver->overflowed;
    if (receiver->overflowed) ++receiver->rejected;
    *frame = receiver->buffer;
    *length = receiver->used;
    receiver->used = 0;
    receiver->overflowed = 0;
    return complete;
}
