/* The rig's device logic (see device.h). */
#include "device.h"

#include <string.h>

#define LATCHED (RIG_STATUS_WATCHDOG | RIG_STATUS_ESTOP | RIG_STATUS_FAULT)

void rig_device_init(rig_device *device, uint32_t boot_id, uint32_t counts_per_rev, uint16_t board_limit_ma,
                     uint16_t tick_rate_hz) {
    memset(device, 0, sizeof *device);
    device->boot_id = boot_id;
    device->counts_per_rev = counts_per_rev;
    device->board_limit_ma = board_limit_ma;
    device->tick_rate_hz = tick_rate_hz;
    device->watchdog_ms = 50;
    device->limit_ma = board_limit_ma;
    device->slew_ma_per_ms = 0; /* 0: no slew limit */
}

static size_t header(rig_device *device, uint8_t type, uint32_t now_us, uint8_t *payload) {
    payload[0] = type;
    rig_put16(payload + 1, device->seq++);
    rig_put32(payload + 3, now_us);
    return RIG_HEADER_SIZE;
}

static size_t nack(rig_device *device, uint16_t seq, uint8_t reason, uint32_t now_us, uint8_t *out) {
    uint8_t payload[RIG_MAX_PAYLOAD];
    size_t n = header(device, RIG_NACK, now_us, payload);
    rig_put16(payload + n, seq);
    payload[n + 2] = reason;
    return rig_frame_encode(payload, n + 3, out);
}

size_t rig_device_state(rig_device *device, uint32_t now_us, const rig_sensors *sensors, uint8_t *out) {
    uint8_t payload[RIG_MAX_PAYLOAD];
    size_t n = header(device, RIG_STATE, now_us, payload);
    rig_put32(payload + n, (uint32_t)(sensors->position - device->zero_offset));
    rig_put32(payload + n + 4, (uint32_t)sensors->velocity);
    rig_put16(payload + n + 8, (uint16_t)sensors->measured_ma);
    rig_put16(payload + n + 10, (uint16_t)device->applied_ma);
    rig_put16(payload + n + 12, device->ack_seq);
    rig_put16(payload + n + 14, device->status);
    return rig_frame_encode(payload, n + 16, out);
}

static size_t info(rig_device *device, uint32_t now_us, uint8_t *out) {
    uint8_t payload[RIG_MAX_PAYLOAD];
    size_t n = header(device, RIG_INFO, now_us, payload);
    rig_put16(payload + n, RIG_PROTOCOL_VERSION);
    rig_put16(payload + n + 2, RIG_FIRMWARE_VERSION);
    rig_put32(payload + n + 4, device->boot_id);
    rig_put32(payload + n + 8, device->counts_per_rev);
    rig_put16(payload + n + 12, device->board_limit_ma);
    rig_put16(payload + n + 14, device->tick_rate_hz);
    rig_put16(payload + n + 16, device->watchdog_ms);
    rig_put16(payload + n + 18, device->stream_rate_hz);
    payload[n + 20] = 0;
    return rig_frame_encode(payload, n + 21, out);
}

static void stop(rig_device *device) {
    device->target_ma = 0;
    device->applied_ma = 0;
    device->status &= (uint16_t)~RIG_STATUS_ARMED;
}

size_t rig_device_handle(rig_device *device, const uint8_t *wire, size_t length, uint32_t now_us,
                         const rig_sensors *sensors, uint8_t *reply) {
    uint8_t payload[RIG_MAX_PAYLOAD];
    int size = rig_frame_decode(wire, length, payload);
    if (size < 0) {
        ++device->rejected;
        /* A wrong length under a good CRC is the host's own frame: refused by its seq. Anything
         * else may be noise: dropped without a reply. */
        if (size == RIG_ERR_LENGTH) return nack(device, rig_get16(payload + 1), RIG_NACK_LENGTH, now_us, reply);
        return 0;
    }
    uint8_t type = payload[0];
    uint16_t seq = rig_get16(payload + 1);
    const uint8_t *fields = payload + RIG_HEADER_SIZE;
    switch (type) {
    case RIG_HELLO:
        return info(device, now_us, reply);
    case RIG_PING: {
        uint8_t pong[RIG_MAX_PAYLOAD];
        size_t n = header(device, RIG_PONG, now_us, pong);
        memcpy(pong + n, fields, 4);
        return rig_frame_encode(pong, n + 4, reply);
    }
    case RIG_CONFIG: {
        uint16_t watchdog = rig_get16(fields), limit = rig_get16(fields + 2);
        if (watchdog == 0 || limit == 0) return nack(device, seq, RIG_NACK_VALUE, now_us, reply);
        device->watchdog_ms = watchdog;
        device->limit_ma = limit < device->board_limit_ma ? limit : device->board_limit_ma;
        device->slew_ma_per_ms = rig_get16(fields + 4);
        device->stream_rate_hz = rig_get16(fields + 6);
        break;
    }
    case RIG_ARM:
        if (device->status & RIG_STATUS_ESTOP) return nack(device, seq, RIG_NACK_ESTOP, now_us, reply);
        if (device->status & LATCHED) return nack(device, seq, RIG_NACK_WATCHDOG, now_us, reply);
        device->status |= RIG_STATUS_ARMED;
        device->last_cmd_us = now_us;
        break;
    case RIG_DISARM:
        stop(device);
        break;
    case RIG_CMD: {
        if (device->status & RIG_STATUS_ESTOP) return nack(device, seq, RIG_NACK_ESTOP, now_us, reply);
        if (device->status & LATCHED) return nack(device, seq, RIG_NACK_WATCHDOG, now_us, reply);
        if (!(device->status & RIG_STATUS_ARMED)) return nack(device, seq, RIG_NACK_NOT_ARMED, now_us, reply);
        int32_t wanted = (int16_t)rig_get16(fields), limit = device->limit_ma;
        int32_t clamped = wanted > limit ? limit : (wanted < -limit ? -limit : wanted);
        device->status = (uint16_t)(clamped != wanted ? device->status | RIG_STATUS_LIMITED
                                                      : device->status & ~RIG_STATUS_LIMITED);
        device->target_ma = (int16_t)clamped;
        device->last_cmd_us = now_us;
        break;
    }
    case RIG_ZERO:
        device->zero_offset = sensors->position;
        device->status |= RIG_STATUS_ZEROED;
        break;
    case RIG_ESTOP:
        stop(device);
        device->status |= RIG_STATUS_ESTOP;
        break;
    case RIG_CLEAR:
        device->status &= (uint16_t)~(LATCHED | RIG_STATUS_LIMITED);
        break;
    default: /* a device-to-host type sent to the device */
        return nack(device, seq, RIG_NACK_UNKNOWN_TYPE, now_us, reply);
    }
    device->ack_seq = seq;
    return rig_device_state(device, now_us, sensors, reply);
}

int16_t rig_device_tick(rig_device *device, uint32_t now_us) {
    uint32_t elapsed_us = now_us - device->last_tick_us; /* wraps correctly */
    device->last_tick_us = now_us;
    if ((device->status & RIG_STATUS_ARMED) && now_us - device->last_cmd_us > (uint32_t)device->watchdog_ms * 1000u) {
        stop(device);
        device->status |= RIG_STATUS_WATCHDOG;
    }
    if (!(device->status & RIG_STATUS_ARMED)) {
        device->applied_ma = 0;
        return 0;
    }
    int32_t step = device->target_ma - device->applied_ma;
    if (device->slew_ma_per_ms) {
        int32_t most = (int32_t)((uint64_t)device->slew_ma_per_ms * elapsed_us / 1000u);
        if (step > most) step = most;
        if (step < -most) step = -most;
    }
    device->applied_ma = (int16_t)(device->applied_ma + step);
    return device->applied_ma;
}
