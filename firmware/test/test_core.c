/* Host unit tests of the firmware core: handshake, commands, watchdog (across the 2^32 ms wrap
 * and over 40 simulated days), CONFIG ranges and NACKs, interlocks, air and face sensor faults,
 * polarity dead time, telemetry scheduling, NTC conversion and its readable window. Time is
 * simulated (milliseconds). */
#include "../core/board.h"
#include "../core/chamber_core.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

static int failures;
#define CHECK(cond, ...) do { if (!(cond)) { failures++; fprintf(stderr, "FAIL %s:%d: ", \
    __FILE__, __LINE__); fprintf(stderr, __VA_ARGS__); fputc('\n', stderr); } } while (0)

static pc_frame last_reply;
static int replies;
static uint16_t seq_out;

static void send(pc_core *c, uint8_t type, const uint8_t *d, size_t n, uint32_t now)
{
    uint8_t frame[PC_MAX_FRAME], tx[PC_MAX_FRAME];
    size_t len = pc_encode_frame(frame, sizeof frame, 0x01, 0x02, type, seq_out++, d, n), tx_len;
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

static void command(pc_core *c, int16_t duty, uint8_t enable, uint32_t now)
{
    uint8_t d[3] = {(uint8_t)duty, (uint8_t)((uint16_t)duty >> 8), enable};
    send(c, PC_COMMAND, d, 3, now);
}

static void hello(pc_core *c, uint16_t version, uint32_t now)
{
    uint8_t d[2] = {(uint8_t)version, (uint8_t)(version >> 8)};
    send(c, PC_HELLO, d, 2, now);
}

static uint8_t config(pc_core *c, pc_config k, uint32_t now)
{
    uint16_t v[7] = {k.watchdog_ms, (uint16_t)k.face_min, (uint16_t)k.face_max,
                     (uint16_t)k.air_min, (uint16_t)k.air_max, k.dead_time_ms,
                     k.telemetry_period_ms};
    uint8_t d[14];
    for (int i = 0; i < 7; i++) {
        d[2 * i] = (uint8_t)v[i];
        d[2 * i + 1] = (uint8_t)(v[i] >> 8);
    }
    last_reply.type = 0;
    send(c, PC_CONFIG, d, 14, now);
    return last_reply.type == PC_ACK ? last_reply.data[2] : 0xFF;
}

static uint8_t status(void) { return last_reply.type == PC_ACK ? last_reply.data[2] : 0xFF; }

static pc_sensors ok_sensors(void)
{
    pc_sensors s = {1, 1, {2000}, {500}, 5000};
    return s;
}

static void test_readable_window(const pc_readable *r)
{
    /* hand calculation: v = 2.45 V -> R = 5100 (3.3 / 2.45 - 1) = 1769 Ohm ->
     * 1 / (1/298.15 + ln(0.17694) / 3950) - 273.15 = 69.84 degC; v = 0.15 V -> 107.1 kOhm ->
     * -20.26 degC */
    CHECK(r->face_hi >= 6979 && r->face_hi <= 6989, "NTC reads up to %d (69.84 degC)", r->face_hi);
    CHECK(r->face_lo >= -2031 && r->face_lo <= -2021, "NTC reads down to %d (-20.26 degC)",
          r->face_lo);
    {
        pc_config d = pc_default_config(r);
        CHECK(pc_config_check(&d, r) == PC_ACK_OK, "the default configuration is valid");
        CHECK(d.face_max <= r->face_hi && d.face_min >= r->face_lo, "default face limits readable");
    }
}

static void test_handshake(const pc_readable *r)
{
    pc_core c;
    pc_sensors s = ok_sensors();
    pc_core_init(&c, 0, r);
    command(&c, 5000, 1, 0);
    CHECK(status() == PC_ACK_STATE, "a COMMAND before HELLO is refused (wrong state)");
    CHECK(config(&c, pc_default_config(r), 0) == PC_ACK_STATE, "CONFIG before HELLO refused");
    CHECK(pc_core_step(&c, 1, &s) == 0 && (c.faults & PC_FAULT_NO_HANDSHAKE),
          "no duty before the handshake");
    hello(&c, 2, 2);
    CHECK(last_reply.type == PC_HELLO_ACK && last_reply.data[0] == PC_PROTOCOL_VERSION,
          "HELLO_ACK states the device's version");
    command(&c, 5000, 1, 3);
    CHECK(status() == PC_ACK_VERSION, "a v2 host is refused");
    CHECK(config(&c, pc_default_config(r), 3) == PC_ACK_VERSION, "and so is its CONFIG");
    hello(&c, 1, 4);
    command(&c, 5000, 1, 5);
    CHECK(status() == PC_ACK_OK, "after a matching HELLO the command is accepted");
    CHECK(pc_core_step(&c, 6, &s) == 5000 && c.faults == 0, "50 %% heating applied");
    command(&c, 12000, 1, 7);
    CHECK(status() == PC_ACK_RANGE, "|duty| > 100 %% refused");
    /* a HELLO of another version mid-connection stops the PWM at the next tick */
    hello(&c, 7, 8);
    CHECK(pc_core_step(&c, 9, &s) == 0 && (c.faults & PC_FAULT_NO_HANDSHAKE),
          "a mismatched HELLO mid-session stops the PWM");
    command(&c, 5000, 1, 10);
    CHECK(status() == PC_ACK_VERSION && pc_core_step(&c, 11, &s) == 0, "and refuses commands");
    /* a matching HELLO mid-session starts a new one: zero until the next COMMAND */
    hello(&c, 1, 12);
    command(&c, 5000, 1, 13);
    CHECK(pc_core_step(&c, 14, &s) == 5000, "new session driving");
    hello(&c, 1, 15);
    CHECK(pc_core_step(&c, 16, &s) == 0 && (c.faults & PC_FAULT_DISABLED),
          "a new HELLO zeroes the duty until the host commands again");
}

static void test_config(const pc_readable *r)
{
    pc_core c;
    pc_config k = pc_default_config(r), bad;
    pc_core_init(&c, 0, r);
    hello(&c, 1, 0);
    CHECK(config(&c, k, 1) == PC_ACK_OK, "the default configuration accepted");
    bad = k; bad.watchdog_ms = 99;
    CHECK(config(&c, bad, 2) == PC_ACK_WATCHDOG, "watchdog 99 ms refused");
    bad = k; bad.watchdog_ms = 2001;
    CHECK(config(&c, bad, 2) == PC_ACK_WATCHDOG, "watchdog 2001 ms refused");
    bad = k; bad.watchdog_ms = 65000;
    CHECK(config(&c, bad, 2) == PC_ACK_WATCHDOG, "watchdog 65 s refused");
    bad = k; bad.watchdog_ms = 100;
    CHECK(config(&c, bad, 2) == PC_ACK_OK, "watchdog 100 ms accepted");
    bad.watchdog_ms = 2000;
    CHECK(config(&c, bad, 2) == PC_ACK_OK, "watchdog 2000 ms accepted");
    bad = k; bad.dead_time_ms = 0;
    CHECK(config(&c, bad, 3) == PC_ACK_DEAD_TIME, "dead time 0 refused");
    bad = k; bad.dead_time_ms = 99;
    CHECK(config(&c, bad, 3) == PC_ACK_DEAD_TIME, "dead time 99 ms refused");
    bad = k; bad.face_max = 16500;
    CHECK(config(&c, bad, 4) == PC_ACK_FACE_LIMITS, "a 165 degC face limit the NTC cannot read");
    bad = k; bad.face_min = bad.face_max;
    CHECK(config(&c, bad, 4) == PC_ACK_FACE_LIMITS, "empty face range refused");
    bad = k; bad.air_min = -5000;
    CHECK(config(&c, bad, 4) == PC_ACK_AIR_LIMITS, "air limit below what the sensors read");
    bad = k; bad.telemetry_period_ms = 0;
    CHECK(config(&c, bad, 4) == PC_ACK_TELEMETRY, "telemetry period 0 refused");
    CHECK(c.cfg.watchdog_ms == 2000 && c.cfg.dead_time_ms == k.dead_time_ms,
          "a refused CONFIG leaves the accepted one in force");
}

static void test_watchdog(const pc_readable *r)
{
    pc_core c;
    pc_sensors s = ok_sensors();
    uint32_t t = 7, zero_at = 0;
    uint8_t hb[4] = {0};
    pc_core_init(&c, 0, r);
    hello(&c, 1, 0);
    command(&c, 5000, 1, t);
    for (; t < 2000; t++)
        if (pc_core_step(&c, t, &s) == 0) {
            zero_at = t;
            break;
        }
    CHECK(zero_at > 0 && zero_at - 7u == (uint32_t)c.cfg.watchdog_ms + 1u,
          "watchdog zeroed the PWM %u ms after the last command (limit %u)",
          (unsigned)(zero_at - 7), c.cfg.watchdog_ms);
    CHECK(c.faults & PC_FAULT_WATCHDOG, "watchdog fault flag");
    send(&c, PC_HEARTBEAT, hb, 4, t + 1);
    CHECK(pc_core_step(&c, t + 2, &s) == 0, "a HEARTBEAT does not revive the last command");
    command(&c, 5000, 1, t + 20);
    CHECK(pc_core_step(&c, t + 15, &s) == 5000 && !(c.faults & PC_FAULT_WATCHDOG),
          "a command stamped after the tick's time is fresh (no unsigned wrap)");
    /* heartbeats alone do not keep the duty on */
    for (uint32_t k = t + 20; k < t + 2000; k += 50)
        send(&c, PC_HEARTBEAT, hb, 4, k);
    CHECK(pc_core_step(&c, t + 2000, &s) == 0 && (c.faults & PC_FAULT_WATCHDOG),
          "heartbeats every 50 ms for 2 s: the watchdog still expires");
}

static void test_watchdog_wrap_and_40_days(const pc_readable *r)
{
    /* boot 3 s before the 2^32 ms wrap; commands every 100 ms across the wrap: no false trip */
    pc_core c;
    pc_sensors s = ok_sensors();
    uint32_t t0 = 0xFFFFFFFFu - 3000u, t = t0, last = t0;
    int tripped = 0, revived = 0;
    uint64_t k, days40 = 40ull * 86400ull * 1000ull;
    pc_core_init(&c, t0, r);
    hello(&c, 1, t0);
    for (k = 0; k < 6000; k++, t++) {
        if (k % 100 == 0) {
            command(&c, 3000, 1, t);
            last = t;
        }
        tripped |= pc_core_step(&c, t, &s) != 3000;
    }
    CHECK(!tripped && t < t0, "commands every 100 ms across the wrap keep the duty on");
    /* then silence for 40 simulated days, a tick every 997 ms (and every ms near the 2^31 and
     * 2^32 ms ages, where a signed or modular age would come back as fresh) */
    for (k = 0; k < days40;) {
        uint64_t age = k + (t - last);
        int16_t d = pc_core_step(&c, (uint32_t)(last + age), &s);
        if (age > c.cfg.watchdog_ms + 1u && (d != 0 || !(c.faults & PC_FAULT_WATCHDOG)))
            revived++;
        age %= 1ull << 31;
        k += (age > (1ull << 31) - 5000 || age < 5000) ? 1 : 997;
    }
    CHECK(revived == 0, "silence for 40 days: the duty came back %d times", revived);
    /* a tick after exactly 2^31 + 100 ms with no tick in between (a stalled loop): still off */
    pc_core_init(&c, 0, r);
    hello(&c, 1, 0);
    command(&c, 3000, 1, 0);
    CHECK(pc_core_step(&c, 1, &s) == 3000, "driving");
    CHECK(pc_core_step(&c, (1u << 31) + 100u, &s) == 0, "a 24.9-day-old command is not fresh");
    CHECK(pc_core_step(&c, 0u, &s) == 0, "latched: stays off even at an age of 2^32 ms");
    command(&c, 3000, 1, 5);
    CHECK(pc_core_step(&c, 5, &s) == 3000, "a new COMMAND re-arms it");
}

static void test_interlocks(const pc_readable *r)
{
    pc_core c;
    uint32_t t = 3000;
    pc_sensors s = ok_sensors(), hot = s, cold = s, warm_air = s, gone = s, no_air = s,
               air_failed = s;
    uint8_t out[PC_MAX_FRAME];
    pc_decoder dec;
    pc_frame f;
    size_t n;
    int got = 0;
    pc_core_init(&c, 0, r);
    hello(&c, 1, 0);
    hot.face[0] = 6600;
    cold.face[0] = -1900;
    warm_air.air[0] = 6100;
    gone.face[0] = PC_NO_READING;
    no_air.n_air = 0;
    air_failed.n_air = 2;
    air_failed.air[1] = PC_NO_READING;
    command(&c, 4000, 1, t);
    CHECK(pc_core_step(&c, t, &hot) == 0 && (c.faults & PC_FAULT_FACE_HOT), "hot face");
    n = pc_core_telemetry(&c, t, &hot, out, sizeof out);
    pc_decoder_init(&dec);
    for (size_t k = 0; k < n; k++)
        got += pc_decoder_feed(&dec, out[k], &f);
    CHECK(got == 1 && (f.data[6] | (f.data[7] << 8)) == c.faults &&
          (f.data[6] & PC_FAULT_FACE_HOT) && f.data[4] == 0 && f.data[5] == 0,
          "telemetry reports the fault and the zero duty");
    command(&c, -4000, 1, t);
    CHECK(pc_core_step(&c, t, &cold) == 0 && (c.faults & PC_FAULT_FACE_COLD), "cold face");
    CHECK(pc_core_step(&c, t, &warm_air) == 0 && (c.faults & PC_FAULT_AIR_RANGE), "hot air");
    command(&c, 4000, 1, t);
    CHECK(pc_core_step(&c, t + 1, &gone) == 0 && (c.faults & PC_FAULT_SENSOR), "NTC gone");
    CHECK(pc_core_step(&c, t + 2, &no_air) == 0 && (c.faults & PC_FAULT_SENSOR),
          "no air sensor: zero and a fault");
    CHECK(pc_core_step(&c, t + 3, &air_failed) == 0 && (c.faults & PC_FAULT_SENSOR),
          "one failed air sensor of two: zero and a fault");
    CHECK(pc_core_step(&c, t + 4, &s) == 4000 && c.faults == 0, "sensors back: driving");
    pc_core_board_fault(&c);
    CHECK(pc_core_step(&c, t + 5, &s) == 0 && (c.faults & PC_FAULT_CONFIG),
          "a failed board initialisation: zero, flagged, every tick");
    CHECK(pc_core_step(&c, t + 6, &s) == 0 && (c.faults & PC_FAULT_CONFIG), "and it stays");
    c.board_faults = 0;
    command(&c, 0, 0, t + 7);
    CHECK(pc_core_step(&c, t + 7, &s) == 0 && (c.faults & PC_FAULT_DISABLED), "disabled");
}

static void test_dead_time(const pc_readable *r)
{
    pc_core c;
    pc_sensors s = ok_sensors();
    pc_config k = pc_default_config(r);
    uint32_t t = 5000, first = 0;
    pc_core_init(&c, 0, r);
    hello(&c, 1, 0);
    k.dead_time_ms = PC_CFG_DEAD_TIME_MIN_MS;
    CHECK(config(&c, k, 1) == PC_ACK_OK, "the shortest dead time");
    command(&c, 6000, 1, t);
    CHECK(pc_core_step(&c, t, &s) == 6000, "heating");
    command(&c, -6000, 1, t + 10);
    for (uint32_t m = t + 10; m < t + 1000; m++) {
        if (m % 100 == 0)
            command(&c, -6000, 1, m);
        int16_t d = pc_core_step(&c, m, &s);
        CHECK(d <= 0, "never heats after the reversal (%d at %u)", d, (unsigned)m);
        if (d < 0 && !first)
            first = m;
    }
    CHECK(first == t + 10u + 100u, "+60 %% -> -60 %%: cooling starts 100 ms after (at +%u ms)",
          (unsigned)(first - t - 10));
}

static void test_telemetry(const pc_readable *r)
{
    pc_core c;
    pc_sensors s = ok_sensors();
    uint8_t out[PC_MAX_FRAME];
    int sent = 0;
    pc_decoder dec;
    pc_frame f;
    pc_core_init(&c, 0, r);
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

static void test_ntc(void)
{
    const float vref = 3.3f, rf = 5100.0f, r25 = 10000.0f, beta = 3950.0f;
    float v25 = vref * rf / (rf + r25);
    uint32_t code = (uint32_t)lrintf(v25 / vref * 4095.0f * 16.0f);
    int16_t t = pc_ntc_centi(code, 16, 4095, vref, 0.15f, 2.45f, rf, r25, beta);
    CHECK(t >= 2497 && t <= 2503, "25 degC read as %d", t);
    CHECK(pc_ntc_centi(16u * 4000u, 16, 4095, vref, 0.15f, 2.45f, rf, r25, beta) ==
          PC_NO_READING, "above the window: no reading");
    CHECK(pc_ntc_centi(0, 16, 4095, vref, 0.15f, 2.45f, rf, r25, beta) == PC_NO_READING,
          "an open NTC (0 V): no reading");
}

int main(void)
{
    pc_readable r = pc_board_readable();
    test_readable_window(&r);
    test_handshake(&r);
    test_config(&r);
    test_watchdog(&r);
    test_watchdog_wrap_and_40_days(&r);
    test_interlocks(&r);
    test_dead_time(&r);
    test_telemetry(&r);
    test_ntc();
    if (failures)
        fprintf(stderr, "%d failure(s)\n", failures);
    else
        printf("core: all tests passed\n");
    return failures ? 1 : 0;
}
