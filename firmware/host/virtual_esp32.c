/* Virtual ESP32: the firmware's portable core with a simulated HAL, speaking the protocol on a
 * pseudo-terminal, so integration tests drive the real firmware logic.
 *
 *   build/virtual_esp32 [--period-ms 10]
 * prints "PTY /dev/pts/N" on stdout, then runs until stdin closes or SIGTERM. The simulated
 * sensors follow a first-order face model driven by the applied duty (face settles at
 * 20 + 60 * duty degC, tau 20 s) and an air node that follows the face; lines on stdin
 * "face T" / "air T" / "nan" override them (tests feed faults). */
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

static volatile sig_atomic_t stop;
static void on_signal(int sig) { (void)sig; stop = 1; }

static uint32_t now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint32_t)(ts.tv_sec * 1000u + ts.tv_nsec / 1000000u);
}

int main(int argc, char **argv)
{
    int period = 10, master;
    double face = 20.0, air = 20.0;
    int override_face = 0, override_air = 0;
    double face_set = 0, air_set = 0;
    pc_core core;
    struct termios tio;
    uint32_t last = now_ms();
    if (argc > 2 && strcmp(argv[1], "--period-ms") == 0)
        period = atoi(argv[2]);
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    master = posix_openpt(O_RDWR | O_NOCTTY);
    if (master < 0 || grantpt(master) || unlockpt(master)) {
        perror("virtual_esp32: pty");
        return 1;
    }
    if (tcgetattr(master, &tio) == 0) {
        cfmakeraw(&tio);
        tcsetattr(master, TCSANOW, &tio);
    }
    fcntl(master, F_SETFL, O_NONBLOCK);
    printf("PTY %s\n", ptsname(master));
    fflush(stdout);
    pc_core_init(&core, last);
    while (!stop) {
        struct pollfd fds[2] = {{master, POLLIN, 0}, {0, POLLIN, 0}};
        uint8_t rx[256], tx[PC_MAX_FRAME];
        size_t tx_len;
        pc_sensors s;
        uint32_t t;
        double dt;
        int16_t duty;
        poll(fds, 2, period);
        t = now_ms();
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
        }
        for (;;) {
            ssize_t n = read(master, rx, sizeof rx);
            if (n <= 0)
                break;
            for (ssize_t i = 0; i < n; i++) {
                pc_core_rx_byte(&core, rx[i], t, tx, sizeof tx, &tx_len);
                if (tx_len && write(master, tx, tx_len) < 0 && errno != EAGAIN)
                    stop = 1;
            }
        }
        dt = (t - last) / 1000.0;
        last = t;
        face += (20.0 + 60.0 * core.duty_applied / 10000.0 - face) * (1.0 - exp(-dt / 20.0));
        air += (face - air) * (1.0 - exp(-dt / 200.0));
        s.n_face = 1;
        s.n_air = 1;
        s.face[0] = override_face == 2 ? PC_NO_READING
                    : (int16_t)lrint(100.0 * (override_face ? face_set : face));
        s.air[0] = (int16_t)lrint(100.0 * (override_air ? air_set : air));
        s.humidity = 5000;
        duty = pc_core_step(&core, t, &s);
        (void)duty;                                 /* the simulated bridge: read back above */
        tx_len = pc_core_telemetry(&core, t, &s, tx, sizeof tx);
        if (tx_len && write(master, tx, tx_len) < 0 && errno != EAGAIN)
            stop = 1;
    }
    close(master);
    return 0;
}
