/* How a board runs the device logic: the main loop of a rig's firmware, with the board's own
 * functions (the hal_ declarations) left to the port. Compiled, not run, by the unit tests
 * (tests/test_firmware.py), so that the example keeps up with device.h.
 *
 * Each pass: hand every received byte to the receiver and answer each complete frame; on every
 * control tick (tick_rate_hz), run the watchdog and slew and drive the motor; when streaming is
 * configured, send STATE at stream_rate_hz. */
#include "device.h"
#include "protocol.h"

/* The port provides these. */
uint32_t hal_micros(void);                /* a free-running microsecond clock (wraps) */
int hal_uart_read(uint8_t *byte);         /* 1 with a byte, 0 when none is waiting */
void hal_uart_write(const uint8_t *data, size_t length);
void hal_read_sensors(rig_sensors *sensors);
void hal_drive_current(int16_t milliamps); /* the motor driver's current loop */
uint32_t hal_boot_id(void);               /* random at every boot (a reboot loses the encoder zero) */

#define COUNTS_PER_REV 16384u /* a 14-bit encoder */
#define BOARD_LIMIT_MA 1000u
#define TICK_RATE_HZ 1000u

void rig_main(void) {
    rig_device device;
    rig_receiver receiver;
    rig_sensors sensors;
    uint8_t reply[RIG_MAX_WIRE];
    rig_device_init(&device, hal_boot_id(), COUNTS_PER_REV, BOARD_LIMIT_MA, TICK_RATE_HZ);
    rig_receiver_init(&receiver);
    uint32_t next_tick = hal_micros(), next_stream = next_tick;
    for (;;) {
        uint8_t byte;
        while (hal_uart_read(&byte)) {
            const uint8_t *frame;
            size_t length;
            if (rig_receiver_feed(&receiver, byte, &frame, &length)) {
                hal_read_sensors(&sensors);
                size_t n = rig_device_handle(&device, frame, length, hal_micros(), &sensors, reply);
                if (n) hal_uart_write(reply, n);
            }
        }
        uint32_t now = hal_micros();
        if ((int32_t)(now - next_tick) >= 0) {
            next_tick += 1000000u / TICK_RATE_HZ;
            hal_drive_current(rig_device_tick(&device, now));
        }
        if (device.stream_rate_hz && (int32_t)(now - next_stream) >= 0) {
            next_stream += 1000000u / device.stream_rate_hz;
            hal_read_sensors(&sensors);
            hal_uart_write(reply, rig_device_state(&device, now, &sensors, reply));
        }
    }
}
