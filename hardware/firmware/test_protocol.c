/* Unit tests of the reference firmware's protocol core and device logic, on a PC:
 *
 *   gcc -std=c99 -Wall -Wextra -Werror -pedantic protocol.c device.c test_protocol.c -o test_protocol
 *   ./test_protocol ../test_vectors.txt
 *
 * The vectors are the ones the Python side is tested against (tests/test_protocol.py). Prints
 * "ok N checks" and exits 0, or prints each failure and exits 1. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "device.h"
#include "protocol.h"

static int checks, failures;

#define CHECK(condition, ...)                                                                      \
    do {                                                                                           \
        ++checks;                                                                                  \
        if (!(condition)) {                                                                        \
            ++failures;                                                                            \
            printf("FAIL line %d: ", __LINE__);                                                    \
            printf(__VA_ARGS__);                                                                   \
            printf("\n");                                                                          \
        }                                                                                          \
    } while (0)

static size_t unhex(const char *text, uint8_t *out) {
    if (strcmp(text, "-") == 0) return 0;
    size_t n = strlen(text) / 2;
    for (size_t i = 0; i < n; ++i) {
        unsigned value;
        sscanf(text + 2 * i, "%2x", &value);
        out[i] = (uint8_t)value;
    }
    return n;
}

static int reason_code(const char *reason) {
    if (!strcmp(reason, "cobs")) return RIG_ERR_COBS;
    if (!strcmp(reason, "short")) return RIG_ERR_SHORT;
    if (!strcmp(reason, "crc")) return RIG_ERR_CRC;
    if (!strcmp(reason, "unknown-type")) return RIG_ERR_UNKNOWN_TYPE;
    if (!strcmp(reason, "length")) return RIG_ERR_LENGTH;
    return 0;
}

static void run_vectors(const char *path) {
    FILE *file = fopen(path, "r");
    CHECK(file != NULL, "cannot open %s", path);
    if (!file) return;
    static char line[4096], kind[16], given[2048], expected[2048];
    static uint8_t in[1024], want[1024], out[1100];
    int counted = 0;
    while (fgets(line, sizeof line, file)) {
        if (line[0] == '#' || sscanf(line, "%15s %2047s %2047s", kind, given, expected) != 3) continue;
        size_t n = unhex(given, in);
        ++counted;
        if (!strcmp(kind, "crc")) {
            unsigned value;
            sscanf(expected, "%x", &value);
            CHECK(rig_crc16(in, n) == value, "crc of %s: %04x, want %s", given, rig_crc16(in, n), expected);
        } else if (!strcmp(kind, "cobs")) {
            size_t m = unhex(expected, want), got = rig_cobs_encode(in, n, out);
            CHECK(got == m && memcmp(out, want, m) == 0, "cobs of %.40s...", given);
            int back = rig_cobs_decode(want, m, out, sizeof out);
            CHECK(back == (int)n && memcmp(out, in, n) == 0, "cobs decode of %.40s...", expected);
        } else if (!strcmp(kind, "frame")) {
            size_t m = unhex(expected, want), got = rig_frame_encode(in, n, out);
            CHECK(got == m && memcmp(out, want, m) == 0, "frame of %s", given);
            int back = rig_frame_decode(want, m - 1, out);
            CHECK(back == (int)n && memcmp(out, in, n) == 0, "frame decode of %s: %d", expected, back);
        } else if (!strcmp(kind, "bad")) {
            int back = rig_frame_decode(in, n, out);
            CHECK(back == reason_code(expected), "bad %s: %d, want %s", given, back, expected);
        }
    }
    fclose(file);
    CHECK(counted > 30, "only %d vectors in %s", counted, path);
}

/* -- the device: talk to it as the host does ------------------------------------------------ */

static uint16_t host_seq;
static uint8_t reply[RIG_MAX_WIRE], payload[RIG_MAX_PAYLOAD];

static size_t send(rig_device *device, uint8_t type, const uint8_t *fields, size_t size, uint32_t now_us,
                   const rig_sensors *sensors) {
    uint8_t message[RIG_MAX_PAYLOAD], wire[RIG_MAX_WIRE];
    message[0] = type;
    rig_put16(message + 1, ++host_seq);
    rig_put32(message + 3, now_us);
    memcpy(message + RIG_HEADER_SIZE, fields, size);
    size_t n = rig_frame_encode(message, RIG_HEADER_SIZE + size, wire);
    size_t got = rig_device_handle(device, wire, n - 1, now_us, sensors, reply);
    if (got) rig_frame_decode(reply, got - 1, payload);
    return got;
}

static size_t command(rig_device *device, int16_t ma, uint32_t now_us, const rig_sensors *sensors) {
    uint8_t fields[2];
    rig_put16(fields, (uint16_t)ma);
    return send(device, RIG_CMD, fields, 2, now_us, sensors);
}

static void test_device(void) {
    rig_device device;
    rig_sensors sensors = {1000, 5, 0};
    rig_device_init(&device, 0xB007u, 16384, 1000, 1000);

    CHECK(send(&device, RIG_HELLO, (const uint8_t *)"\x01\x00", 2, 0, &sensors) && payload[0] == RIG_INFO,
          "HELLO gets INFO");
    CHECK(rig_get32(payload + RIG_HEADER_SIZE + 4) == 0xB007u, "INFO carries the boot id");

    command(&device, 100, 1000, &sensors);
    CHECK(payload[0] == RIG_NACK && payload[RIG_HEADER_SIZE + 2] == RIG_NACK_NOT_ARMED, "CMD unarmed is refused");

    uint8_t config[8];
    rig_put16(config, 50);
    rig_put16(config + 2, 2000); /* above the board's 1000: the board's limit wins */
    rig_put16(config + 4, 0);
    rig_put16(config + 6, 0);
    send(&device, RIG_CONFIG, config, 8, 2000, &sensors);
    CHECK(payload[0] == RIG_STATE && device.limit_ma == 1000, "CONFIG is acknowledged, limit %u", device.limit_ma);

    send(&device, RIG_ZERO, NULL, 0, 3000, &sensors);
    sensors.position = 1010;
    send(&device, RIG_ARM, NULL, 0, 4000, &sensors);
    CHECK(rig_get16(payload + RIG_HEADER_SIZE + 14) & RIG_STATUS_ARMED, "ARM arms");
    CHECK((int32_t)rig_get32(payload + RIG_HEADER_SIZE) == 10, "positions count from ZERO");

    uint16_t seq_of_cmd = (uint16_t)(host_seq + 1);
    command(&device, 1500, 5000, &sensors);
    CHECK(payload[0] == RIG_STATE && rig_get16(payload + RIG_HEADER_SIZE + 12) == seq_of_cmd, "STATE acks the CMD");
    CHECK(device.target_ma == 1000 && (device.status & RIG_STATUS_LIMITED), "1500 mA is clamped to 1000");
    CHECK(rig_device_tick(&device, 6000) == 1000, "no slew: the target at once");

    command(&device, -200, 10000, &sensors);
    CHECK(rig_device_tick(&device, 59000) == -200, "49 ms after a CMD: still driving");
    CHECK(rig_device_tick(&device, 60001) == 0 && (device.status & RIG_STATUS_WATCHDOG), "50 ms without CMD: watchdog");
    CHECK(!(device.status & RIG_STATUS_ARMED), "the watchdog disarms");
    command(&device, 100, 61000, &sensors);
    CHECK(payload[0] == RIG_NACK && payload[RIG_HEADER_SIZE + 2] == RIG_NACK_WATCHDOG, "latched until CLEAR");
    send(&device, RIG_ARM, NULL, 0, 62000, &sensors);
    CHECK(payload[0] == RIG_NACK, "ARM refused while latched");
    send(&device, RIG_CLEAR, NULL, 0, 63000, &sensors);
    send(&device, RIG_ARM, NULL, 0, 64000, &sensors);
    CHECK(device.status & RIG_STATUS_ARMED, "CLEAR then ARM re-arms");

    rig_put16(config + 4, 10); /* slew 10 mA/ms */
    send(&device, RIG_CONFIG, config, 8, 64500, &sensors);
    rig_device_tick(&device, 65000);
    command(&device, 500, 65000, &sensors);
    CHECK(rig_device_tick(&device, 70000) == 50, "slew: 10 mA/ms for 5 ms, got %d", device.applied_ma);
    send(&device, RIG_ESTOP, NULL, 0, 71000, &sensors);
    CHECK(rig_device_tick(&device, 71001) == 0 && (device.status & RIG_STATUS_ESTOP), "ESTOP zeroes at once");
    command(&device, 100, 72000, &sensors);
    CHECK(payload[0] == RIG_NACK && payload[RIG_HEADER_SIZE + 2] == RIG_NACK_ESTOP, "CMD refused after ESTOP");

    uint8_t token[4] = {1, 2, 3, 4};
    send(&device, RIG_PING, token, 4, 73000, &sensors);
    CHECK(payload[0] == RIG_PONG && memcmp(payload + RIG_HEADER_SIZE, token, 4) == 0, "PING is answered in kind");

    uint8_t wire[RIG_MAX_WIRE], message[RIG_MAX_PAYLOAD] = {RIG_CMD, 1, 0, 0, 0, 0, 0, 0x10, 0};
    size_t n = rig_frame_encode(message, RIG_HEADER_SIZE + 2, wire);
    wire[3] ^= 0x01;
    uint32_t before = device.rejected;
    CHECK(rig_device_handle(&device, wire, n - 1, 74000, &sensors, reply) == 0 && device.rejected == before + 1,
          "a corrupt frame is dropped and counted");

    /* A CMD with three bytes of fields under a good CRC: not noise (noise fails the CRC), the
     * host's own frame, so it is refused by its seq, counted, and not acknowledged. */
    uint8_t bad_length[RIG_MAX_PAYLOAD] = {RIG_CMD, 0x34, 0x12, 0, 0, 0, 0, 0x10, 0, 0};
    n = rig_frame_encode(bad_length, RIG_HEADER_SIZE + 3, wire);
    before = device.rejected;
    uint16_t acked = device.ack_seq;
    size_t got = rig_device_handle(&device, wire, n - 1, 74500, &sensors, reply);
    CHECK(got > 0 && rig_frame_decode(reply, got - 1, payload) == RIG_HEADER_SIZE + 3 && payload[0] == RIG_NACK &&
              rig_get16(payload + RIG_HEADER_SIZE) == 0x1234 && payload[RIG_HEADER_SIZE + 2] == RIG_NACK_LENGTH,
          "a bad length under a good CRC is refused with NACK %d by its seq", RIG_NACK_LENGTH);
    CHECK(device.rejected == before + 1 && device.ack_seq == acked, "a refused length is counted, not acknowledged");

    rig_receiver receiver;
    rig_receiver_init(&receiver);
    const uint8_t *frame = NULL;
    size_t length = 0;
    int frames = 0;
    for (int i = 0; i < 200; ++i) frames += rig_receiver_feed(&receiver, 0x11, &frame, &length);
    frames += rig_receiver_feed(&receiver, 0, &frame, &length);
    CHECK(frames == 0 && receiver.rejected == 1, "an overlong frame is dropped");
    n = rig_frame_encode(message, RIG_HEADER_SIZE + 2, wire);
    for (size_t i = 0; i < n; ++i) frames += rig_receiver_feed(&receiver, wire[i], &frame, &length);
    CHECK(frames == 1 && length == n - 1 && rig_frame_decode(frame, length, payload) == RIG_HEADER_SIZE + 2,
          "the next frame is received whole");
}

int main(int argc, char **argv) {
    run_vectors(argc > 1 ? argv[1] : "../test_vectors.txt");
    test_device();
    if (failures) {
        printf("%d of %d checks failed\n", failures, checks);
        return 1;
    }
    printf("ok %d checks\n", checks);
    return 0;
}
