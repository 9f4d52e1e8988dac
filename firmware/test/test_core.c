/* Host unit tests of the firmware core: handshake, commands, watchdog, interlocks, polarity
 * dead time, telemetry scheduling, NTC conversion. Time is simulated (milliseconds). */
#include "../core/chamber_core.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

static int failures;
#define CHECK(cond, ...) do { if (!(cond)) { failures++; fprintf(stderr, "FAIL %s:%d: ", \
    __FILE__, __LINE__); fprintf(stderr, __VA_ARGS__); fputc('\n', stderr); } } while (0)

static pc_frame last_reply;
static int replies;

static void send(pc_core *c, uint8_t type, uint16_t seq, const uint8_t *d, size_t n,
                 uint32_t now)
{
    uint8_t frame[PC_MAX_FRAME], tx[PC_MAX_FRAME];
    size_t len = pc_encode_frame(frame, sizeof frame, 0x01, 0x02, type, seq, d, n), tx_len;
    for (size_t i = 0; i < len; i++) {
        pc_core_rx_byte(c, frame[i], now, tx, sizeof tx, &tx_len);
        if (tx_len) {
            pc_decoder dec;
            pc_decoder_init(&dec);
            for (size_t k = 0; k < tx_len; k++)
                if (pc_decoder_feed(&dec, tx[k], &last_reply))
                    replies++;
        }
    }
}

static void command(pc_core *c, uint16_t seq, int16_t duty, uint8_t enable, uint32_t now)
{
    uint8_t d[3] = {(uint8_t)duty, (uint8_t)((uint16_t)duty >> 8), enable};
    send(c, PC_COMMAND, seq, d, 3, now);
}

static void hello(pc_core *c, uint16_t version, uint32_t now)
{
    uint8_t d[2] = {(uint8_t)version, (uint8_t)(version >> 8)};
    send(c, PC_HELLO, 0, d, 2, now);
}

static pc_sensors ok_sensors(void)
{
    pc_sensors s = {1, 1, {2000}, {500}, 5000};
    return s;
}

int main(void)
{
    pc_core c;
    pc_sensors s = ok_sensors();
    uint8_t out[PC_MAX_FRAME];

    /* handshake: commands before HELLO, or after a mismatched HELLO, are refused */
    pc_core_init(&c, 0);
    command(&c, 1, 5000, 1, 0);
    CHECK(last_reply.type == PC_ACK && last_reply.data[2] == PC_ACK_VERSION, "no HELLO yet");
    CHECK(pc_core_step(&c, 1, &s) == 0, "no duty before the handshake");
    hello(&c, 2, 2);
    CHECK(last_reply.type == PC_HELLO_ACK && last_reply.data[0] == PC_PROTOCOL_VERSION,
          "HELLO_ACK states the device's version");
    command(&c, 2, 5000, 1, 3);
    CHECK(last_reply.data[2] == PC_ACK_VERSION, "a v2 host is refused");
    hello(&c, 1, 4);
    command(&c, 3, 5000, 1, 5);
    CHECK(last_reply.data[2] == PC_ACK_OK, "after a matching HELLO the command is accepted");
    CHECK(pc_core_step(&c, 6, &s) == 5000, "50 %% heating applied");
    command(&c, 4, 12000, 1, 7);
    CHECK(last_reply.data[2] == PC_ACK_RANGE, "|duty| > 100 %% refused");

    /* watchdog: commands stop -> zero within the configured period */
    {
        uint32_t t = 7, zero_at = 0;
        for (; t < 2000; t++)
            if (pc_core_step(&c, t, &s) == 0) {
                zero_at = t;
                break;
            }
        CHECK(zero_at > 0 && zero_at - 7u <= (uint32_t)c.cfg.watchdog_ms + 1u,
              "watchdog zeroed the PWM %u ms after the last command (limit %u)",
              (unsigned)(zero_at - 7), c.cfg.watchdog_ms);
        CHECK(c.faults & PC_FAULT_WATCHDOG, "watchdog fault flag");
        uint8_t hb[4] = {0};
        send(&c, PC_HEARTBEAT, 5, hb, 4, t + 1);
        CHECK(pc_core_step(&c, t + 2, &s) == 5000, "a heartbeat revives the last command");
        send(&c, PC_HEARTBEAT, 6, hb, 4, t + 20);
        CHECK(pc_core_step(&c, t + 15, &s) == 5000 && !(c.faults & PC_FAULT_WATCHDOG),
              "a heartbeat stamped after the tick's time is fresh (no unsigned wrap)");
    }

    /* interlocks: a face or the air past its limit, or a failed sensor, forces zero duty and
     * a fault flag that telemetry reports */
    {
        uint32_t t = 3000;
        pc_sensors hot = ok_sensors(), cold = ok_sensors(), warm_air = ok_sensors();
        pc_decoder dec;
        pc_frame f;
        size_t n;
        int got = 0;
        hot.face[0] = 16600;
        cold.face[0] = -1600;
        warm_air.air[0] = 6100;
        command(&c, 6, 4000, 1, t);
        CHECK(pc_core_step(&c, t, &hot) == 0 && (c.faults & PC_FAULT_FACE_HOT), "hot face");
        c.tx_started = 0;
        n = pc_core_telemetry(&c, t, &hot, out, sizeof out);
        pc_decoder_init(&dec);
        for (size_t k = 0; k < n; k++)
            got += pc_decoder_feed(&dec, out[k], &f);
        CHECK(got == 1 && (f.data[6] | (f.data[7] << 8)) == c.faults &&
              (f.data[6] & PC_FAULT_FACE_HOT) && f.data[4] == 0 && f.data[5] == 0,
              "telemetry reports the fault and the zero duty");
        command(&c, 61, -4000, 1, t);
        CHECK(pc_core_step(&c, t, &cold) == 0 && (c.faults & PC_FAULT_FACE_COLD), "cold face");
        CHECK(pc_core_step(&c, t, &warm_air) == 0 && (c.faults & PC_FAULT_AIR_RANGE), "hot air");
        command(&c, 62, 4000, 1, t);
        pc_sensors gone = ok_sensors();
        gone.face[0] = PC_NO_READING;
        CHECK(pc_core_step(&c, t + 1, &gone) == 0 && (c.faults & PC_FAULT_SENSOR), "NTC gone");
        command(&c, 7, 0, 0, t + 2);
        CHECK(pc_core_step(&c, t + 2, &s) == 0 && (c.faults & PC_FAULT_DISABLED), "disabled");
    }

    /* polarity reversal: zero for dead_time_ms, then the new polarity */
    {
        uint32_t t = 5000, first = 0;
        command(&c, 8, 6000, 1, t);
        CHECK(pc_core_step(&c, t, &s) == 6000, "heating");
        command(&c, 9, -6000, 1, t + 10);
        for (uint32_t k = t + 10; k < t + 1000; k++) {
            if (k % 100 == 0)
                command(&c, (uint16_t)(10 + k), -6000, 1, k);
            int16_t d = pc_core_step(&c, k, &s);
            CHECK(d <= 0, "never heats after the reversal (%d at %u)", d, (unsigned)k);
            if (d < 0 && !first)
                first = k;
        }
        CHECK(first >= t + 10u + (uint32_t)c.cfg.dead_time_ms && first <= t + 11u + (uint32_t)c.cfg.dead_time_ms,
              "cooling starts after the %u ms dead time (at +%u ms)", c.cfg.dead_time_ms,
              (unsigned)(first - t - 10));
    }

    /* telemetry every telemetry_period_ms */
    {
        int sent = 0;
        pc_decoder dec;
        pc_frame f;
        pc_decoder_init(&dec);
        for (uint32_t t = 10000; t < 11000; t++) {
            size_t n = pc_core_telemetry(&c, t, &s, out, sizeof out);
            for (size_t k = 0; k < n; k++)
                sent += pc_decoder_feed(&dec, out[k], &f);
        }
        CHECK(sent == 10, "10 telemetry frames in 1 s at 100 ms (got %d)", sent);
        /* ticks every 7 ms: still one frame per 100 ms on average (no drift to 105 ms) */
        sent = 0;
        for (uint32_t t = 20000; t < 30000; t += 7) {
            size_t n = pc_core_telemetry(&c, t, &s, out, sizeof out);
            for (size_t k = 0; k < n; k++)
                sent += pc_decoder_feed(&dec, out[k], &f);
        }
        CHECK(sent == 100, "100 frames in 10 s with a 7 ms tick (got %d)", sent);
        CHECK(f.type == PC_TELEMETRY && pc_valid_length(f.type, f.data, f.data_len),
              "telemetry frame is valid");
    }

    /* NTC: 25 degC at the divider midpoint value; outside the ADC window: no reading */
    {
        const float vref = 3.3f, rf = 5100.0f, r25 = 10000.0f, beta = 3950.0f;
        float v25 = vref * rf / (rf + r25);
        uint32_t code = (uint32_t)lrintf(v25 / vref * 4095.0f * 16.0f);
        int16_t t = pc_ntc_centi(code, 16, 4095, vref, 0.15f, 2.45f, rf, r25, beta);
        CHECK(t >= 2497 && t <= 2503, "25 degC read as %d", t);
        CHECK(pc_ntc_centi(16u * 4000u, 16, 4095, vref, 0.15f, 2.45f, rf, r25, beta) ==
              PC_NO_READING, "above the window: no reading");
    }

    if (failures)
        fprintf(stderr, "%d failure(s)\n", failures);
    else
        printf("core: all tests passed\n");
    return failures ? 1 : 0;
}
