/* Virtual ESP32: the firmware's portable core with a simulated HAL, speaking the protocol on a
 * pseudo-terminal, so integration tests drive the real firmware logic.
 *
 *   build/virtual_esp32 [--period-ms 10] [--speed 1 | --lockstep] [--link PATH] [--air0 C]
 *                       [--ambient 20]
 *
 * prints "PTY /dev/pts/N" on stdout, then runs until stdin closes or SIGTERM.
 *
 * --speed S   device time runs S times faster than wall time (the core's clock, the plant and
 *             telemetry all follow device time), so minutes of control pass in seconds.
 * --lockstep  device time stands still until stdin says "step N [C]": wait until C COMMAND
 *             frames have arrived since the last plug (default 0), then advance N ms in ticks of
 *             --period-ms, and print "STEPPED <device_ms> <commands since plug>". Frames that
 *             arrive meanwhile are handled at the frozen time. A test then decides when device
 *             time passes, so its results do not depend on the machine's load.
 * --link PATH a symbolic link to the current pty: "unplug" / "plug" close the pty and open a
 *             new one behind the same PATH, like a USB device leaving and coming back.
 * --air0 C    start in the plant's steady state with the air at C degC (default: ambient).
 *
 * The simulated chamber is the identified plant of Table 5 of the paper, read from
 * config/models.yaml through the generated build/plant_model.h, sampled every 100 ms of device
 * time: duty -> face through the heating or cooling FOPDT (gain from the D = 0 ambient steady
 * state, its time constant, its dead time), face -> air through G_T. The face NTC reads only
 * inside the board's window (core/board.h): outside it, "no reading".
 *
 * Lines on stdin: "face T" / "air T" override a sensor, "nan" kills the face sensor, "airnan"
 * the air sensor, "model" returns to the plant; "unplug" / "plug" as above; "status" prints
 * "STATUS <device_ms> <applied duty, 0.01 %> <fault flags> <air, 0.01 degC> <commands>". */
#define _XOPEN_SOURCE 600
#define _DEFAULT_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "../core/board.h"
#include "../core/chamber_core.h"
#include "plant_model.h"

/* Table 5 (config/models.yaml): gains (face degC per unit duty; air per face), time constants
 * and dead times, s */
#define OMEGA_HEAT PLANT_OMEGA_HEAT
#define OMEGA_COOL PLANT_OMEGA_COOL
#define TAU_HEAT_S PLANT_TAU_HEAT_S
#define TAU_COOL_S PLANT_TAU_COOL_S
#define L_HEAT_S PLANT_L_HEAT_S
#define L_COOL_S PLANT_L_COOL_S
#define GAMMA PLANT_GAMMA
#define TAU_AIR_S PLANT_TAU_AIR_S
#define L_AIR_S PLANT_L_AIR_S
#define STEP_MS 100u
#define HIST 4096                 /* > the longest dead time / step (checked) */

static volatile sig_atomic_t stop;
static void on_signal(int sig) { (void)sig; stop = 1; }

static double wall_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec * 1e3 + ts.tv_nsec / 1e6;
}

typedef struct {
    double ambient, face, air;
    double duty_hist[HIST], face_hist[HIST];
    unsigned k;                    /* steps taken */
} plant;

static double delayed(const double *h, unsigned k, double delay_s)
{
    unsigned n = (unsigned)lrint(delay_s * 1000.0 / STEP_MS);
    return h[(k + HIST - n) % HIST];
}

static void plant_init(plant *p, double ambient, double air0)
{
    double face = ambient + (air0 - ambient) / GAMMA;
    double duty = face >= ambient ? (face - ambient) / OMEGA_HEAT : (face - ambient) / OMEGA_COOL;
    p->ambient = ambient;
    p->face = face;
    p->air = air0;
    p->k = 0;
    for (int i = 0; i < HIST; i++) {
        p->duty_hist[i] = duty;    /* the history of the steady state it starts in */
        p->face_hist[i] = face;
    }
}

static void plant_step(plant *p, double duty)
{
    double d, target, tau, dt = STEP_MS / 1000.0;
    p->duty_hist[p->k % HIST] = duty;
    p->face_hist[p->k % HIST] = p->face;
    d = delayed(p->duty_hist, p->k, duty >= 0 ? L_HEAT_S : L_COOL_S);
    target = p->ambient + (d >= 0 ? OMEGA_HEAT : OMEGA_COOL) * d;
    tau = d >= 0 ? TAU_HEAT_S : TAU_COOL_S;
    p->face += (target - p->face) * (1.0 - exp(-dt / tau));
    target = p->ambient + GAMMA * (delayed(p->face_hist, p->k, L_AIR_S) - p->ambient);
    p->air += (target - p->air) * (1.0 - exp(-dt / TAU_AIR_S));
    p->k++;
}

static int16_t readable(double c, int16_t lo, int16_t hi)
{
    long v = lrint(100.0 * c);
    return v < lo || v > hi ? PC_NO_READING : (int16_t)v;
}

static void read_sensors(pc_sensors *s, const plant *p, const pc_readable *r, int override_face,
                         double face_set, int override_air, double air_set)
{
    s->n_face = 1;
    s->n_air = 1;
    s->face[0] = override_face == 2 ? PC_NO_READING
                 : readable(override_face ? face_set : p->face, r->face_lo, r->face_hi);
    s->air[0] = override_air == 2 ? PC_NO_READING
                : readable(override_air ? air_set : p->air, r->air_lo, r->air_hi);
    s->humidity = 5000;
}

static int open_pty(const char *link)
{
    struct termios tio;
    int m = posix_openpt(O_RDWR | O_NOCTTY);
    if (m < 0 || grantpt(m) || unlockpt(m)) {
        perror("virtual_esp32: pty");
        return -1;
    }
    if (tcgetattr(m, &tio) == 0) {
        cfmakeraw(&tio);
        tcsetattr(m, TCSANOW, &tio);
    }
    fcntl(m, F_SETFL, O_NONBLOCK);
    if (link) {
        char tmp[4096];
        snprintf(tmp, sizeof tmp, "%s.new", link);
        unlink(tmp);
        if (symlink(ptsname(m), tmp) || rename(tmp, link)) {
            perror("virtual_esp32: link");
            close(m);
            return -1;
        }
    }
    printf("PTY %s\n", ptsname(m));
    fflush(stdout);
    return m;
}

static void send_all(int fd, const uint8_t *tx, size_t n)
{
    if (fd >= 0 && n && write(fd, tx, n) < 0 && errno != EAGAIN && errno != EIO)
        stop = 1;
}

typedef struct {
    pc_core core;
    plant pl;
    pc_readable readable;
    int master;
    uint32_t t, t_plant;
    uint32_t commands_at_plug;         /* core.rx_commands when the pty was (re)opened */
    int override_face, override_air;
    double face_set, air_set;
} device;

/* the frames that have arrived, handled at the current device time */
static void service_rx(device *d)
{
    uint8_t rx[256], tx[PC_MAX_FRAME];
    size_t tx_len;
    for (;;) {
        ssize_t n = d->master >= 0 ? read(d->master, rx, sizeof rx) : 0;
        if (n <= 0)
            break;
        for (ssize_t i = 0; i < n; i++) {
            pc_core_rx_byte(&d->core, rx[i], d->t, tx, sizeof tx, &tx_len);
            send_all(d->master, tx, tx_len);
        }
    }
}

/* the control tick and the plant every STEP_MS of device time, then telemetry when due */
static void tick(device *d)
{
    uint8_t tx[PC_MAX_FRAME];
    size_t tx_len;
    pc_sensors s;
    while (d->t - d->t_plant >= STEP_MS) {
        d->t_plant += STEP_MS;
        read_sensors(&s, &d->pl, &d->readable, d->override_face, d->face_set, d->override_air,
                     d->air_set);
        /* the core sees the current device time t, which the received bytes were stamped
         * with; the plant integrates in STEP_MS steps behind it */
        plant_step(&d->pl, pc_core_step(&d->core, d->t, &s) / 10000.0);
    }
    read_sensors(&s, &d->pl, &d->readable, d->override_face, d->face_set, d->override_air,
                 d->air_set);
    tx_len = pc_core_telemetry(&d->core, d->t, &s, tx, sizeof tx);
    send_all(d->master, tx, tx_len);
}

static uint32_t commands_since_plug(const device *d)
{
    return d->core.rx_commands - d->commands_at_plug;
}

/* lockstep "step N C": wait (at frozen device time) for C commands since the plug, at most
 * 30 s of wall time so a broken test fails instead of hanging, then advance N ms */
static void lockstep(device *d, unsigned long n_ms, unsigned long commands, int period)
{
    double give_up = wall_ms() + 30000.0;
    while (!stop && d->master >= 0 && commands_since_plug(d) < commands && wall_ms() < give_up) {
        struct pollfd fd = {d->master, POLLIN, 0};
        poll(&fd, 1, 10);
        service_rx(d);
    }
    for (unsigned long k = 0; k < n_ms && !stop; k += (unsigned long)period) {
        d->t += (uint32_t)period;
        service_rx(d);
        tick(d);
    }
    printf("STEPPED %lu %lu\n", (unsigned long)d->t, (unsigned long)commands_since_plug(d));
    fflush(stdout);
}

int main(int argc, char **argv)
{
    int period = 10, lockstep_mode = 0;
    double speed = 1.0, ambient = 20.0, air0 = NAN, t0;
    const char *link = NULL;
    static device dev;
    static char in[1024];
    size_t in_len = 0;
    device *d = &dev;
    for (int i = 1; i < argc; i++) {
        const char *val = i + 1 < argc ? argv[i + 1] : NULL;
        if (strcmp(argv[i], "--lockstep") == 0) {
            lockstep_mode = 1;
            continue;
        }
        if (!val) {
            fprintf(stderr, "virtual_esp32: %s needs a value\n", argv[i]);
            return 2;
        }
        if (strcmp(argv[i], "--period-ms") == 0)
            period = atoi(val);
        else if (strcmp(argv[i], "--speed") == 0)
            speed = atof(val);
        else if (strcmp(argv[i], "--link") == 0)
            link = val;
        else if (strcmp(argv[i], "--air0") == 0)
            air0 = atof(val);
        else if (strcmp(argv[i], "--ambient") == 0)
            ambient = atof(val);
        else {
            fprintf(stderr, "virtual_esp32: unknown option %s\n", argv[i]);
            return 2;
        }
        i++;
    }
    if (!(speed > 0) || period < 1 || period > 1000) {
        fprintf(stderr, "virtual_esp32: --speed must be > 0 and --period-ms in 1...1000\n");
        return 2;
    }
    if (lrint(fmax(fmax(L_HEAT_S, L_COOL_S), L_AIR_S) * 1000.0 / STEP_MS) >= HIST) {
        fprintf(stderr, "virtual_esp32: a dead time of config/models.yaml is longer than the "
                "%d-step history\n", HIST);
        return 2;
    }
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    signal(SIGPIPE, SIG_IGN);
    plant_init(&d->pl, ambient, isnan(air0) ? ambient : air0);
    d->readable = pc_board_readable();
    d->master = open_pty(link);
    if (d->master < 0)
        return 1;
    t0 = wall_ms();
    d->t = d->t_plant = 0;
    pc_core_init(&d->core, d->t, &d->readable);
    while (!stop) {
        struct pollfd fds[2] = {{d->master, POLLIN, 0}, {0, POLLIN, 0}};
        poll(fds, 2, period);
        if (!lockstep_mode)
            d->t = (uint32_t)((wall_ms() - t0) * speed);    /* device time, ms */
        if (fds[1].revents & (POLLIN | POLLHUP)) {
            /* stdin by read(), not stdio: lines that arrive together are all handled now */
            ssize_t got = read(0, in + in_len, sizeof in - 1 - in_len);
            char *nl;
            if (got <= 0)
                break;                              /* stdin closed: the test is done */
            in_len += (size_t)got;
            in[in_len] = 0;
            while ((nl = strchr(in, '\n')) != NULL) {
                char line[128];
                unsigned long n_ms, commands = 0;
                size_t n = (size_t)(nl - in) + 1;
                snprintf(line, sizeof line, "%.*s", (int)(n < sizeof line ? n : sizeof line - 1),
                         in);
                memmove(in, in + n, in_len - n + 1);
                in_len -= n;
                if (strncmp(line, "nan", 3) == 0)
                    d->override_face = 2;
                else if (strncmp(line, "airnan", 6) == 0)
                    d->override_air = 2;
                else if (sscanf(line, "face %lf", &d->face_set) == 1 && isfinite(d->face_set))
                    d->override_face = 1;
                else if (sscanf(line, "air %lf", &d->air_set) == 1 && isfinite(d->air_set))
                    d->override_air = 1;
                else if (strncmp(line, "model", 5) == 0)
                    d->override_face = d->override_air = 0;
                else if (strncmp(line, "unplug", 6) == 0 && d->master >= 0) {
                    close(d->master);                   /* the host's reads now fail */
                    d->master = -1;
                    if (link)
                        unlink(link);
                } else if (strncmp(line, "plug", 4) == 0 && d->master < 0) {
                    d->master = open_pty(link);
                    if (d->master < 0)
                        return 1;
                    d->commands_at_plug = d->core.rx_commands;
                } else if (strncmp(line, "status", 6) == 0) {
                    printf("STATUS %lu %d %u %ld %lu\n", (unsigned long)d->t, d->core.duty_applied,
                           d->core.faults, lrint(100.0 * d->pl.air),
                           (unsigned long)commands_since_plug(d));
                    fflush(stdout);
                } else if (lockstep_mode && sscanf(line, "step %lu %lu", &n_ms, &commands) >= 1) {
                    lockstep(d, n_ms, commands, period);
                }
            }
            if (in_len == sizeof in - 1)
                in_len = 0;                         /* a line too long: dropped */
        }
        service_rx(d);
        if (!lockstep_mode)
            tick(d);
    }
    if (d->master >= 0)
        close(d->master);
    if (link)
        unlink(link);
    return 0;
}
