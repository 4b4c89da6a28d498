/* The rig's device logic, independent of its hardware: message handling, the current limit and
 * slew, the watchdog, the e-stop. The board's main loop feeds it received frames and calls
 * rig_device_tick once per control tick (see main_example.c).
 *
 * Safety rules (docs/hardware-protocol.md):
 * - the motor current is zero unless armed, and never beyond the smaller of the board's and the
 *   configured limit (a clamped command sets the LIMITED bit);
 * - no CMD for watchdog_ms while armed: the current goes to zero, the device disarms and
 *   latches WATCHDOG until CLEAR;
 * - ESTOP zeroes the current at once and latches until CLEAR; a latched device refuses ARM and
 *   CMD with a NACK;
 * - the applied current moves towards the command by at most slew_ma_per_ms per millisecond. */
#ifndef RIG_DEVICE_H
#define RIG_DEVICE_H

#include <stddef.h>
#include <stdint.h>

#include "protocol.h"

#define RIG_FIRMWARE_VERSION 0x0100u /* 1.0 */

typedef struct {
    int32_t position;    /* the encoder's raw multi-turn count (STATE reports it from the last ZERO) */
    int32_t velocity;    /* counts per second */
    int16_t measured_ma; /* the current sensor */
} rig_sensors;

typedef struct {
    /* what the board is */
    uint32_t boot_id;
    uint32_t counts_per_rev;
    uint16_t board_limit_ma;
    uint16_t tick_rate_hz;
    /* configuration (CONFIG) */
    uint16_t watchdog_ms;
    uint16_t limit_ma;
    uint16_t slew_ma_per_ms;
    uint16_t stream_rate_hz;
    /* state */
    uint16_t status;
    int16_t target_ma;
    int16_t applied_ma;
    uint16_t ack_seq;
    uint16_t seq;         /* of the device's own messages */
    uint32_t last_cmd_us; /* when the last accepted CMD (or ARM) arrived */
    uint32_t last_tick_us;
    int32_t zero_offset;  /* raw position at the last ZERO */
    uint32_t rejected;    /* frames rejected: corrupt ones dropped, bad lengths refused */
} rig_device;

void rig_device_init(rig_device *device, uint32_t boot_id, uint32_t counts_per_rev, uint16_t board_limit_ma,
                     uint16_t tick_rate_hz);

/* Handle one received frame (without its delimiter) at time now_us; writes the reply frame
 * (INFO, STATE, PONG or NACK, delimiter included) into reply and returns its length, or 0 when
 * the frame was corrupt (corrupt frames are dropped without reply; the host counts them as
 * missing acknowledgements). A frame whose CRC holds but whose fields' length is not its type's
 * is the host's own: it is counted as rejected too, and refused with NACK RIG_NACK_LENGTH. */
size_t rig_device_handle(rig_device *device, const uint8_t *wire, size_t length, uint32_t now_us,
                         const rig_sensors *sensors, uint8_t *reply);

/* One control tick at now_us: watchdog and slew. Returns the current to drive, in mA. */
int16_t rig_device_tick(rig_device *device, uint32_t now_us);

/* A STATE frame of the device's present state (streaming, or a reply). */
size_t rig_device_state(rig_device *device, uint32_t now_us, const rig_sensors *sensors, uint8_t *out);

#endif
