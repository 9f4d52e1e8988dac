/* Virtual ESP32: the firmware's portable core with a simulated HAL, speaking the protocol on a
 * pseudo-terminal, so integration tests drive the real firmware logic.
 *
 *   build/virtual_esp32 [--period-ms 10] [--speed 1] [--link PATH] [--air0 C] [--ambient 20]
 *
 * prints "PTY /dev/pts/N" on stdout, then runs until stdin closes or SIGTERM.
 *
 * --speed S   device time runs S times faster than wall time (the core's clock, the plant and
 *             telemetry all follow device time), so minutes of control pass in seconds.
 * --link PATH a symbolic link to the current pty: "unplug" / "plug" close the pty and open a
 *             new one behind the same PATH, like a USB device leaving and coming back.
 * --air0 C    start in the plant's steady state with the air at C degC (default: ambient).
 *
 * The simulated chamber is the identified plant of Table 5 (SPEC.md section 3) sampled every
 * 100 ms of device time: duty -> face through the heating or cooling FOPDT (gain from the D = 0
 * ambient steady state, its time constant, its dead time), face -> air through G_T.
 *
 * Lines on stdin: "face T" / "air T" override a sensor, "nan" kills the face sensor, "model"
 * returns to the plant; "unplug" / "plug" as above; "status" prints
 * "STATUS <device_ms> <applied duty, 0.01 %> <fault flags> <air, 0.01 degC>". */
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

#include "../core/chamber_core.h"

/* Table 5: gains (face degC per unit duty; air per face), time constants and dead times, s */
#define OMEGA_HEAT 144.93
#define OMEGA_COOL 34.67
#define TAU_HEAT_S (8.84 * 60.0)
#define TAU_COOL_S (18.17 * 60.0)
#define L_HEAT_S (0.83 * 60.0)
#define L_COOL_S (1.00 * 60.0)
#define GAMMA 0.5441
#define TAU_AIR_S (26.85 * 60.0)
#define L_AIR_S (1.17 * 60.0)
#define STEP_MS 100u
#define HIST 1024                 /* > the longest dead time / step (702) */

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

static void read_sensors(pc_sensors *s, const plant *p, int override_face, double face_set,
                         int override_air, double air_set)
{
    s->n_face = 1;
    s->n_air = 1;
    s->face[0] = override_face == 2 ? PC_NO_READING
                 : (int16_t)lrint(100.0 * (override_face ? face_set : p->face));
    s->air[0] = (int16_t)lrint(100.0 * (override_air ? air_set : p->air));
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

int main(int argc, char **argv)
{
    int period = 10, master;
    double speed = 1.0, ambient = 20.0, air0 = NAN;
    const char *link = NULL;
    int override_face = 0, override_air = 0;
    double face_set = 0, air_set = 0, t0;
    uint32_t t, t_plant;
    pc_core core;
    plant pl;
    for (int i = 1; i + 1 < argc; i += 2) {
        if (strcmp(argv[i], "--period-ms") == 0)
            period = atoi(argv[i + 1]);
        else if (strcmp(argv[i], "--speed") == 0)
            speed = atof(argv[i + 1]);
        else if (strcmp(argv[i], "--link") == 0)
            link = argv[i + 1];
        else if (strcmp(argv[i], "--air0") == 0)
            air0 = atof(argv[i + 1]);
        else if (strcmp(argv[i], "--ambient") == 0)
            ambient = atof(argv[i + 1]);
        else {
            fprintf(stderr, "virtual_esp32: unknown option %s\n", argv[i]);
            return 2;
        }
    }
    if (!(speed > 0)) {
        fprintf(stderr, "virtual_esp32: --speed must be > 0\n");
        return 2;
    }
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    signal(SIGPIPE, SIG_IGN);
    plant_init(&pl, ambient, isnan(air0) ? ambient : air0);
    master = open_pty(link);
    if (master < 0)
        return 1;
    t0 = wall_ms();
    t = t_plant = 0;
    pc_core_init(&core, t);
    while (!stop) {
        struct pollfd fds[2] = {{master, POLLIN, 0}, {0, POLLIN, 0}};
        uint8_t rx[256], tx[PC_MAX_FRAME];
        size_t tx_len;
        pc_sensors s;
        poll(fds, 2, period);
        t = (uint32_t)((wall_ms() - t0) * speed);          /* device time, ms */
        if (fds[1].revents & (POLLIN | POLLHUP)) {
            char line[128];
            if (!fgets(line, sizeof line, stdin))
                break;                              /* stdin closed: the test is done */
            if (sscanf(line, "face %lf", &face_set) == 1)
                override_face = 1;
            else if (sscanf(line, "air %lf", &air_set) == 1)
                override_air = 1;
            else if (strncmp(line, "nan", 3) == 0)
                override_face = 2;
            else if (strncmp(line, "model", 5) == 0)
                override_face = override_air = 0;
            else if (strncmp(line, "unplug", 6) == 0 && master >= 0) {
                close(master);                      /* the host's reads now fail */
                master = -1;
                if (link)
                    unlink(link);
            } else if (strncmp(line, "plug", 4) == 0 && master < 0) {
                master = open_pty(link);
                if (master < 0)
                    return 1;
            } else if (strncmp(line, "status", 6) == 0) {
                printf("STATUS %lu %d %u %ld\n", (unsigned long)t, core.duty_applied,
                       core.faults, lrint(100.0 * pl.air));
                fflush(stdout);
            }
        }
        for (;;) {
            ssize_t n = master >= 0 ? read(master, rx, sizeof rx) : 0;
            if (n <= 0)
                break;
            for (ssize_t i = 0; i < n; i++) {
                pc_core_rx_byte(&core, rx[i], t, tx, sizeof tx, &tx_len);
                send_all(master, tx, tx_len);
            }
        }
        /* the control tick and the plant, every STEP_MS of device time */
        while (t - t_plant >= STEP_MS) {
            t_plant += STEP_MS;
            read_sensors(&s, &pl, override_face, face_set, override_air, air_set);
            /* the core sees the current device time t, which the received bytes were stamped
             * with; the plant integrates in STEP_MS steps behind it */
            plant_step(&pl, pc_core_step(&core, t, &s) / 10000.0);
        }
        read_sensors(&s, &pl, override_face, face_set, override_air, air_set);
        tx_len = pc_core_telemetry(&core, t, &s, tx, sizeof tx);
        send_all(master, tx, tx_len);
    }
    if (master >= 0)
        close(master);
    if (link)
        unlink(link);
    return 0;
}
