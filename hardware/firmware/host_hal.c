/* The firmware in the loop: the board's main loop (main_example.c's rig_main, with protocol.c and
 * device.c: the code that runs on the microcontroller) built for this computer, with a host port
 * of its hal_ functions:
 *
 * - the UART is a raw pseudo-terminal, whose path is printed on the first line of stdout;
 * - the motor drives a simulated pendulum: the rig model J phi'' = k i - m g l sin phi - b phi'
 *   - c tanh(phi' / s) (phi = 0 hanging, SI units), one RK4 step of 1 / TICK_RATE_HZ s per
 *   control tick, the current acting delay_ticks ticks after the firmware drives it;
 * - the encoder quantizes phi to counts_per_rev counts per revolution, the velocity is counts per
 *   second over the last velocity_window ticks, the current sensor adds Gaussian noise;
 * - the clock is the wall clock (CLOCK_MONOTONIC), or with --lockstep-ticks N a virtual one, which
 *   moves only when it is moved: by N ticks after each CMD the firmware receives (the host's
 *   control period: lock-step), and by the line "advance US" on stdin (US microseconds), which
 *   the program answers on stdout with "at US" (the device time) once the ticks up to then ran.
 *   The ticks up to the time it is moved to each run at their own time;
 * - the line's faults in device time: --stall-at S --stall-for D (seconds; the firmware reads
 *   nothing from S to S + D, and what the host sends meanwhile waits in the pseudo-terminal) and
 *   --unplug-at S (the pseudo-terminal is closed: the host's side of the line goes dead, and the
 *   firmware runs on, its watchdog too).
 *
 * These are the Python emulator's rules (hardware/emulator.py), so the driver's tests can run
 * against either. Options (all optional): --seed N, --noise-ma X, --delay-ticks N,
 * --velocity-window N, --boot-id N, --lockstep-ticks N, --stall-at S, --stall-for D,
 * --unplug-at S, --mass, --length, --inertia, --gravity, --torque-constant, --viscous-friction,
 * --coulomb-friction, --coulomb-smoothing (SI units).
 *
 * The process ends on SIGTERM or SIGINT (and on Linux when its parent dies), at the next control tick,
 * printing one JSON line on stderr of what happened: device time, the watchdog trips, the last frame received, when the
 * driven current last became zero, the frames rejected, the reboots and when the line was unplugged. SIGUSR1 reboots
 * the firmware (a new boot id, disarmed, the zero lost; the pseudo-terminal stays): rig_main is left by a longjmp and
 * entered again, as a board's reset would. */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <setjmp.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>
#ifdef __linux__
#include <sys/prctl.h>
#endif

#include "device.h"

void rig_main(void);
void host_rig_device_init(rig_device *device, uint32_t boot_id, uint32_t counts_per_rev, uint16_t board_limit_ma,
                          uint16_t tick_rate_hz);

#define TICK_US 1000u   /* main_example.c's TICK_RATE_HZ: 1 kHz */
#define COUNTS 16384    /* main_example.c's COUNTS_PER_REV */
#define MAX_DELAY 64
#define MAX_WINDOW 256
#define MAX_EVENTS 64

static struct {
    double mass, length, inertia, gravity, torque_constant, viscous, coulomb, smoothing, noise_ma;
    double stall_at, stall_for, unplug_at; /* seconds of device time; negative: never */
    int delay_ticks, velocity_window;
    uint64_t seed;
    uint32_t boot_id;
} opt = {0.125, 0.155, 0.00475, 9.8, 0.06499, 0.00109, 0.001, 1e-2, 5.0, -1.0, 0.0, -1.0, 1, 10, 0, 0};

static int master = -1, slave = -1;
static int virtual_clock = 0, lockstep_ticks = 0, cmd_received = 0, answer_advance = 0;
static uint64_t virtual_us = 0, ticks_run = 0; /* 64 bits: the device time never wraps (hal_micros does) */
static rig_receiver seen; /* the HAL's own view of the frames, to see CMDs in lock-step */
static struct timespec epoch;
static volatile sig_atomic_t stopping = 0, rebooting = 0;
static jmp_buf board_reset;

/* The pendulum and its sensors. */
static double phi = 0.0, omega = 0.0;
static int16_t delay_line[MAX_DELAY + 1]; /* driven currents, oldest first: [0] acts now */
static int32_t counts_history[MAX_WINDOW + 1];
static uint64_t rng_state;

/* What happened, for the closing report. */
static uint64_t watchdog_at[MAX_EVENTS];
static int watchdogs = 0, reboots = 0;
static long long last_received_us = -1, zero_current_us = -1, unplugged_us = -1;
static uint16_t last_status = 0;
static rig_device *running = NULL; /* the device rig_main runs, seen through hal_drive_current */
static uint32_t rejected_before_reboot = 0;

static void on_signal(int number) {
    if (number == SIGUSR1)
        rebooting = 1;
    else
        stopping = 1;
}

static uint64_t next_random(void) { /* xorshift64* */
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return rng_state * 2685821657736338717ull;
}

static double uniform(void) { return ((next_random() >> 11) + 0.5) / 9007199254740992.0; }

static double gaussian(void) { return sqrt(-2.0 * log(uniform())) * cos(2.0 * M_PI * uniform()); }

static double acceleration(double angle, double velocity, double current) {
    double friction = opt.viscous * velocity + opt.coulomb * tanh(velocity / opt.smoothing);
    return (opt.torque_constant * current - opt.mass * opt.gravity * opt.length * sin(angle) - friction) / opt.inertia;
}

static void physics_step(double current, double dt) { /* RK4, as hardware/emulator.py's Pendulum.step */
    double k1p = omega, k1v = acceleration(phi, omega, current);
    double k2p = omega + dt / 2 * k1v, k2v = acceleration(phi + dt / 2 * k1p, omega + dt / 2 * k1v, current);
    double k3p = omega + dt / 2 * k2v, k3v = acceleration(phi + dt / 2 * k2p, omega + dt / 2 * k2v, current);
    double k4p = omega + dt * k3v, k4v = acceleration(phi + dt * k3p, omega + dt * k3v, current);
    phi += dt / 6 * (k1p + 2 * k2p + 2 * k3p + k4p);
    omega += dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v);
}

static long long floor_div(long long a, long long b) { return a / b - ((a % b != 0) && ((a < 0) != (b < 0))); }

/* -- the board's functions ------------------------------------------------------------------ */

/* The device time in microseconds since the start. On the virtual clock, while the ticks up to
 * the time it was moved to are run, the time of the tick being run (each tick at its own time,
 * as the Python emulator runs them), and then that time. */
static uint64_t device_us(void) {
    if (virtual_clock) {
        uint64_t tick = ticks_run * TICK_US;
        return tick < virtual_us ? tick : virtual_us;
    }
    struct timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    return (uint64_t)((now.tv_sec - epoch.tv_sec) * 1000000ll + (now.tv_nsec - epoch.tv_nsec) / 1000);
}

uint32_t hal_micros(void) { return (uint32_t)device_us(); } /* the board's free-running clock wraps */

static void report_and_exit(void);

/* -- the virtual clock ------------------------------------------------------------------------ */

/* Whether the ticks up to the virtual time have run (rig_main ticks at 0, 1000, ... us, one per
 * pass of its loop); first, what a CMD handled since the last call moves the clock by. */
static int virtual_step(void) {
    if (cmd_received) {
        cmd_received = 0;
        virtual_us += (uint64_t)lockstep_ticks * TICK_US;
    }
    if (ticks_run < virtual_us / TICK_US + 1) return 0;
    if (answer_advance) {
        answer_advance = 0;
        printf("at %llu\n", (unsigned long long)virtual_us);
        fflush(stdout);
    }
    return 1;
}

/* A received byte, as the firmware gets it; a whole CMD frame moves the clock once it is handled. */
static int seen_byte(uint8_t byte) {
    const uint8_t *frame;
    size_t length;
    uint8_t payload[RIG_MAX_PAYLOAD];
    if (virtual_clock && rig_receiver_feed(&seen, byte, &frame, &length) &&
        rig_frame_decode(frame, length, payload) > 0 && payload[0] == RIG_CMD)
        cmd_received = 1;
    return 1;
}

/* Nothing to read and no tick due: wait for bytes (when the firmware reads the line) or a line on
 * stdin ("advance US"). */
static void virtual_wait(int reading) {
    struct pollfd ready[2] = {{reading ? master : -1, POLLIN, 0}, {STDIN_FILENO, POLLIN, 0}}; /* -1: not polled */
    struct timespec timeout = {0, 5000000}; /* a signal is noticed within 5 ms */
    if (ppoll(ready, 2, &timeout, NULL) <= 0) return;
    if (ready[0].revents & (POLLHUP | POLLERR)) nanosleep(&timeout, NULL);
    if (ready[1].revents & POLLIN) {
        static char line[64];
        static size_t used = 0;
        ssize_t n = read(STDIN_FILENO, line + used, sizeof line - 1 - used);
        if (n <= 0) { /* the controlling process is gone */
            stopping = 1;
            return;
        }
        used += (size_t)n;
        line[used] = 0;
        char *end;
        while ((end = strchr(line, '\n')) != NULL) {
            unsigned long us;
            if (sscanf(line, "advance %lu", &us) == 1) {
                virtual_us += (uint64_t)us;
                answer_advance = 1;
            }
            used -= (size_t)(end + 1 - line);
            memmove(line, end + 1, used + 1);
        }
        if (used == sizeof line - 1) used = 0; /* an overlong line is dropped */
    }
}

/* The line's faults at device time now (the Python emulator's emulator.stalled and unplug_at). */
static int stalled(uint64_t now) {
    return opt.stall_at >= 0 && opt.stall_at * 1e6 <= (double)now && (double)now < (opt.stall_at + opt.stall_for) * 1e6;
}

static int unplug_due(uint64_t now) { return master >= 0 && opt.unplug_at >= 0 && (double)now >= opt.unplug_at * 1e6; }

/* Nothing to read: wait for a byte (when the firmware reads the line) or the next tick, on the
 * virtual clock for a line on stdin, so that the main loop does not spin a core (a board's loop
 * would; a host shares its cores). */
static void idle(int reading) {
    if (virtual_clock) {
        virtual_wait(reading);
        return;
    }
    uint32_t wait_us = TICK_US - hal_micros() % TICK_US;
    struct timespec timeout = {0, (long)wait_us * 1000};
    struct pollfd ready = {reading ? master : -1, POLLIN, 0};
    if (!reading || (ppoll(&ready, 1, &timeout, NULL) > 0 && (ready.revents & (POLLHUP | POLLERR))))
        nanosleep(&timeout, NULL); /* not reading, or nobody has the port open: wait out the tick */
}

int hal_uart_read(uint8_t *byte) {
    static uint8_t buffer[4096];
    static ssize_t have = 0, at = 0;
    if (rebooting) {
        rebooting = 0;
        have = at = 0;
        longjmp(board_reset, 1);
    }
    if (virtual_clock && stopping) report_and_exit(); /* no time passes on its own: no tick to wait for */
    if (virtual_clock && !virtual_step()) return 0;    /* ticks are due: the main loop runs them first */
    uint64_t now = device_us();
    if (unplug_due(now)) { /* the line goes dead, and what it had not delivered with it */
        close(master);
        close(slave);
        master = slave = -1;
        have = at = 0;
        unplugged_us = (long long)now;
    }
    if (master < 0 || stalled(now)) {
        idle(0);
        return 0;
    }
    if (at < have) {
        *byte = buffer[at++];
        return seen_byte(*byte);
    }
    ssize_t n = read(master, buffer, sizeof buffer);
    if (n > 0) {
        have = n;
        at = 0;
        last_received_us = (long long)now;
        *byte = buffer[at++];
        return seen_byte(*byte);
    }
    idle(1);
    return 0;
}

void hal_uart_write(const uint8_t *data, size_t length) {
    while (length && master >= 0) { /* unplugged: nothing goes out */ /* a full buffer (the host is not reading) loses the rest, as a UART would */
        ssize_t n = write(master, data, length);
        if (n <= 0) return;
        data += n;
        length -= (size_t)n;
    }
}

void hal_read_sensors(rig_sensors *sensors) {
    int window = opt.velocity_window;
    int32_t counts = counts_history[window];
    sensors->position = counts;
    sensors->velocity = (int32_t)floor_div((long long)(counts - counts_history[0]) * 1000000ll / TICK_US, window);
    double measured = delay_line[0] + (opt.noise_ma > 0 ? opt.noise_ma * gaussian() : 0.0);
    sensors->measured_ma = (int16_t)lround(measured);
}

void hal_drive_current(int16_t milliamps) {
    /* One control tick has passed: the physics advances by one tick under the current that acts now. */
    uint64_t now = device_us(); /* one reading: the watchdog's trip and the current it zeroes are at the same time */
    if (running && (running->status & RIG_STATUS_WATCHDOG) && !(last_status & RIG_STATUS_WATCHDOG) &&
        watchdogs < MAX_EVENTS)
        watchdog_at[watchdogs++] = now;
    if (running) last_status = running->status;
    memmove(delay_line, delay_line + 1, sizeof delay_line[0] * (size_t)opt.delay_ticks);
    delay_line[opt.delay_ticks] = milliamps;
    if (milliamps == 0 && zero_current_us < 0) zero_current_us = (long long)now;
    if (milliamps != 0) zero_current_us = -1;
    physics_step(delay_line[0] / 1000.0, TICK_US / 1e6);
    memmove(counts_history, counts_history + 1, sizeof counts_history[0] * (size_t)opt.velocity_window);
    counts_history[opt.velocity_window] = (int32_t)lround(phi / (2 * M_PI) * COUNTS);
    ++ticks_run;
    if (stopping) report_and_exit(); /* after a tick: the report has the device as of the signal */
}

uint32_t hal_boot_id(void) {
    uint32_t id = opt.boot_id && !reboots ? opt.boot_id : (uint32_t)(next_random() >> 32);
    return id ? id : 1;
}

/* -- the process ------------------------------------------------------------------------------ */

static void report_and_exit(void) {
    char line[4096];
    int n = snprintf(line, sizeof line, "{\"device_time_us\": %llu, \"watchdog_us\": [",
                     (unsigned long long)device_us());
    for (int i = 0; i < watchdogs && n < (int)sizeof line - 64; ++i)
        n += snprintf(line + n, sizeof line - (size_t)n, "%s%llu", i ? ", " : "", (unsigned long long)watchdog_at[i]);
    char received[32] = "null", zero[32] = "null", unplugged[32] = "null"; /* null: never, the Python emulator's None */
    if (last_received_us >= 0) snprintf(received, sizeof received, "%lld", last_received_us);
    if (zero_current_us >= 0) snprintf(zero, sizeof zero, "%lld", zero_current_us);
    if (unplugged_us >= 0) snprintf(unplugged, sizeof unplugged, "%lld", unplugged_us);
    n += snprintf(line + n, sizeof line - (size_t)n,
                  "], \"last_received_us\": %s, \"zero_current_us\": %s, \"rejected_frames\": %u, "
                  "\"reboots\": %d, \"unplugged_us\": %s}\n",
                  received, zero, rejected_before_reboot + (running ? running->rejected : 0), reboots, unplugged);
    fputs(line, stderr);
    fflush(stderr);
    exit(0);
}

static int open_pty(char *path, size_t size) {
    master = posix_openpt(O_RDWR | O_NOCTTY);
    if (master < 0 || grantpt(master) || unlockpt(master) || ptsname_r(master, path, size)) return -1;
    slave = open(path, O_RDWR | O_NOCTTY); /* kept open: the master reads EIO while no slave is */
    if (slave < 0) return -1;
    struct termios raw;
    for (int i = 0; i < 2; ++i) { /* no echo, no line discipline: bytes pass as they are */
        int fd = i ? master : slave;
        if (tcgetattr(fd, &raw)) return -1;
        cfmakeraw(&raw);
        if (tcsetattr(fd, TCSANOW, &raw)) return -1;
    }
    return fcntl(master, F_SETFL, fcntl(master, F_GETFL) | O_NONBLOCK);
}

static int option(int argc, char **argv, int *i, const char *name, double *value) {
    if (strcmp(argv[*i], name) || *i + 1 >= argc) return 0;
    char *end;
    *value = strtod(argv[++*i], &end);
    if (*end) {
        fprintf(stderr, "%s takes a number, got %s\n", name, argv[*i]);
        exit(2);
    }
    return 1;
}

int main(int argc, char **argv) {
    double seed = 0, delay = 1, window = 10, boot = 0, lockstep = -1;
    for (int i = 1; i < argc; ++i) {
        if (!(option(argc, argv, &i, "--seed", &seed) || option(argc, argv, &i, "--noise-ma", &opt.noise_ma) ||
              option(argc, argv, &i, "--delay-ticks", &delay) || option(argc, argv, &i, "--velocity-window", &window) ||
              option(argc, argv, &i, "--boot-id", &boot) || option(argc, argv, &i, "--lockstep-ticks", &lockstep) ||
              option(argc, argv, &i, "--stall-at", &opt.stall_at) || option(argc, argv, &i, "--stall-for", &opt.stall_for) ||
              option(argc, argv, &i, "--unplug-at", &opt.unplug_at) || option(argc, argv, &i, "--mass", &opt.mass) ||
              option(argc, argv, &i, "--length", &opt.length) || option(argc, argv, &i, "--inertia", &opt.inertia) ||
              option(argc, argv, &i, "--gravity", &opt.gravity) ||
              option(argc, argv, &i, "--torque-constant", &opt.torque_constant) ||
              option(argc, argv, &i, "--viscous-friction", &opt.viscous) ||
              option(argc, argv, &i, "--coulomb-friction", &opt.coulomb) ||
              option(argc, argv, &i, "--coulomb-smoothing", &opt.smoothing))) {
            fprintf(stderr, "unknown option %s\n", argv[i]);
            return 2;
        }
    }
    if (delay < 0 || delay > MAX_DELAY || window < 1 || window > MAX_WINDOW || opt.smoothing <= 0 ||
        !(opt.stall_for >= 0)) {
        fprintf(stderr, "--delay-ticks must be 0..%d, --velocity-window 1..%d, --coulomb-smoothing > 0, --stall-for >= 0\n",
                MAX_DELAY, MAX_WINDOW);
        return 2;
    }
    if (lockstep >= 0) {
        virtual_clock = 1;
        lockstep_ticks = (int)lockstep;
        rig_receiver_init(&seen);
    }
    opt.delay_ticks = (int)delay;
    opt.velocity_window = (int)window;
    opt.seed = (uint64_t)seed;
    opt.boot_id = (uint32_t)boot;
    rng_state = opt.seed * 0x9E3779B97F4A7C15ull + 0x2545F4914F6CDD1Dull;
#ifdef __linux__
    prctl(PR_SET_PDEATHSIG, SIGTERM); /* never outlive the process that started it */
#endif
    struct sigaction action;
    memset(&action, 0, sizeof action);
    action.sa_handler = on_signal;
    sigaction(SIGTERM, &action, NULL);
    sigaction(SIGINT, &action, NULL);
    sigaction(SIGUSR1, &action, NULL);
    char path[256];
    if (open_pty(path, sizeof path)) {
        perror("cannot open a pseudo-terminal");
        return 1;
    }
    clock_gettime(CLOCK_MONOTONIC, &epoch);
    printf("%s\n", path);
    fflush(stdout);
    if (setjmp(board_reset)) { /* a reboot: the device starts again, the pendulum hangs on */
        ++reboots;
        if (running) rejected_before_reboot += running->rejected;
        running = NULL;
        last_status = 0;
        ticks_run = virtual_us / TICK_US; /* the new main loop's first tick is at the present time */
    }
    rig_main();
    return 0;
}

/* rig_main keeps its device in a local variable; the build compiles main_example.c with
 * -Drig_device_init=host_rig_device_init, so that its call passes through here and the report
 * can read the device. */
void host_rig_device_init(rig_device *device, uint32_t boot_id, uint32_t counts_per_rev, uint16_t board_limit_ma,
                          uint16_t tick_rate_hz) {
    rig_device_init(device, boot_id, counts_per_rev, board_limit_ma, tick_rate_hz);
    running = device;
}
