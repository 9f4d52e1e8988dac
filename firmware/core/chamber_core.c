/* See chamber_core.h. */
#include "chamber_core.h"

#include <math.h>
#include <string.h>

#define FW_MAJOR 0u
#define FW_MINOR 4u

static uint16_t rd16(const uint8_t *b) { return (uint16_t)(b[0] | (b[1] << 8)); }
static void wr16(uint8_t *b, uint16_t v) { b[0] = (uint8_t)v; b[1] = (uint8_t)(v >> 8); }
static void wr32(uint8_t *b, uint32_t v)
{
    for (int k = 0; k < 4; k++)
        b[k] = (uint8_t)(v >> (8 * k));
}

static int16_t clip16(int16_t v, int16_t lo, int16_t hi) { return v < lo ? lo : (v > hi ? hi : v); }

pc_config pc_default_config(const pc_readable *r)
{
    /* faces -18...65 degC (a TEC1-12708's cold face at full cooling from 20 degC ambient is
     * about -15 degC; its hot face must stay well below its 138 degC solder), air -10...60 degC,
     * each clipped into what the sensors can read */
    pc_config c = {500u, -1800, 6500, -1000, 6000, 200u, 100u};
    c.face_min = clip16(c.face_min, r->face_lo, r->face_hi);
    c.face_max = clip16(c.face_max, r->face_lo, r->face_hi);
    c.air_min = clip16(c.air_min, r->air_lo, r->air_hi);
    c.air_max = clip16(c.air_max, r->air_lo, r->air_hi);
    return c;
}

void pc_core_init(pc_core *c, uint32_t now_ms, const pc_readable *readable)
{
    memset(c, 0, sizeof *c);
    c->readable = *readable;
    c->cfg = pc_default_config(readable);
    c->last_cmd_ms = now_ms;
    c->watchdog_tripped = 1;                                /* no command yet */
    c->polarity_since_ms = now_ms - c->cfg.dead_time_ms;   /* idle since before boot */
    pc_decoder_init(&c->dec);
}

void pc_core_board_fault(pc_core *c) { c->board_faults |= PC_FAULT_CONFIG; }

uint8_t pc_config_check(const pc_config *k, const pc_readable *r)
{
    if (k->watchdog_ms < PC_CFG_WATCHDOG_MIN_MS || k->watchdog_ms > PC_CFG_WATCHDOG_MAX_MS)
        return PC_ACK_WATCHDOG;
    if (k->dead_time_ms < PC_CFG_DEAD_TIME_MIN_MS || k->dead_time_ms > PC_CFG_DEAD_TIME_MAX_MS)
        return PC_ACK_DEAD_TIME;
    if (k->telemetry_period_ms < PC_CFG_TELEMETRY_MIN_MS ||
        k->telemetry_period_ms > PC_CFG_TELEMETRY_MAX_MS)
        return PC_ACK_TELEMETRY;
    if (!(k->face_min < k->face_max) || k->face_min < r->face_lo || k->face_max > r->face_hi)
        return PC_ACK_FACE_LIMITS;
    if (!(k->air_min < k->air_max) || k->air_min < r->air_lo || k->air_max > r->air_hi)
        return PC_ACK_AIR_LIMITS;
    return PC_ACK_OK;
}

static size_t reply(pc_core *c, uint8_t type, const uint8_t *data, size_t n, uint8_t *tx,
                    size_t cap)
{
    return pc_encode_frame(tx, cap, 0x02u, 0x01u, type, c->tx_seq++, data, n);
}

static size_t ack(pc_core *c, uint16_t seq, uint8_t status, uint8_t *tx, size_t cap)
{
    uint8_t d[3];
    wr16(d, seq);
    d[2] = status;
    return reply(c, PC_ACK, d, 3, tx, cap);
}

/* a new session (or none): nothing driven until the host commands again */
static void end_session(pc_core *c)
{
    c->enabled = 0;
    c->duty_cmd = 0;
    c->watchdog_tripped = 1;
    c->cfg = pc_default_config(&c->readable);
}

static size_t handle(pc_core *c, const pc_frame *f, uint32_t now_ms, uint8_t *tx, size_t cap)
{
    if (c->rx_seq_known && f->seq != c->next_rx_seq)
        c->rx_lost += (uint16_t)(f->seq - c->next_rx_seq);
    c->next_rx_seq = (uint16_t)(f->seq + 1u);
    c->rx_seq_known = 1;
    c->rx_ok++;
    switch (f->type) {
    case PC_HELLO: {
        uint8_t d[6];
        /* any HELLO starts a new session: the PWM stops until the next COMMAND; one of another
         * version leaves no session at all */
        end_session(c);
        c->hello_ok = rd16(f->data) == PC_PROTOCOL_VERSION ? 1 : -1;
        wr16(d, PC_PROTOCOL_VERSION);
        d[2] = FW_MAJOR;
        d[3] = FW_MINOR;
        d[4] = PC_MAX_FACE;
        d[5] = PC_MAX_AIR;
        return reply(c, PC_HELLO_ACK, d, 6, tx, cap);
    }
    case PC_COMMAND: {
        int16_t duty = (int16_t)rd16(f->data);
        c->rx_commands++;
        if (c->hello_ok != 1)
            return ack(c, f->seq, c->hello_ok ? PC_ACK_VERSION : PC_ACK_STATE, tx, cap);
        if (duty > 10000 || duty < -10000 || f->data[2] > 1u)
            return ack(c, f->seq, PC_ACK_RANGE, tx, cap);
        c->duty_cmd = duty;
        c->enabled = f->data[2];
        c->last_cmd_ms = now_ms;           /* only a COMMAND feeds the watchdog */
        c->watchdog_tripped = 0;
        return ack(c, f->seq, PC_ACK_OK, tx, cap);
    }
    case PC_CONFIG: {
        pc_config k;
        uint8_t status;
        if (c->hello_ok != 1)
            return ack(c, f->seq, c->hello_ok ? PC_ACK_VERSION : PC_ACK_STATE, tx, cap);
        k.watchdog_ms = rd16(f->data);
        k.face_min = (int16_t)rd16(f->data + 2);
        k.face_max = (int16_t)rd16(f->data + 4);
        k.air_min = (int16_t)rd16(f->data + 6);
        k.air_max = (int16_t)rd16(f->data + 8);
        k.dead_time_ms = rd16(f->data + 10);
        k.telemetry_period_ms = rd16(f->data + 12);
        status = pc_config_check(&k, &c->readable);
        if (status == PC_ACK_OK)
            c->cfg = k;
        return ack(c, f->seq, status, tx, cap);
    }
    case PC_HEARTBEAT:
        return 0;                          /* link statistics only: it keeps nothing driven */
    default:
        return ack(c, f->seq, PC_ACK_STATE, tx, cap);
    }
}

void pc_core_rx_byte(pc_core *c, uint8_t byte, uint32_t now_ms, uint8_t *tx, size_t cap,
                     size_t *tx_len)
{
    pc_frame f;
    uint32_t rejected = c->dec.rejected;
    *tx_len = 0;
    if (pc_decoder_feed(&c->dec, byte, &f) && f.dst == 0x02u)
        *tx_len = handle(c, &f, now_ms, tx, cap);
    c->rx_rejected += c->dec.rejected - rejected;
}

int16_t pc_core_step(pc_core *c, uint32_t now_ms, const pc_sensors *s)
{
    uint16_t faults = 0;
    int16_t duty = c->duty_cmd;
    int want;
    /* watchdog: the age is signed (a command stamped a little after this tick's time by another
     * task is fresh), bounded on both sides, and latched once expired, so it can never come
     * back as fresh when the difference wraps (2^31 ms = 24.9 days, 2^32 ms = 49.7 days) */
    if (!c->watchdog_tripped) {
        int32_t age = (int32_t)(now_ms - c->last_cmd_ms);
        if (age > (int32_t)c->cfg.watchdog_ms || age < -(int32_t)c->cfg.watchdog_ms)
            c->watchdog_tripped = 1;
    }
    if (c->watchdog_tripped)
        faults |= PC_FAULT_WATCHDOG;
    if (c->hello_ok != 1)
        faults |= PC_FAULT_NO_HANDSHAKE;
    faults |= c->board_faults;
    if (!c->enabled)
        faults |= PC_FAULT_DISABLED;
    if (s->n_face == 0 || s->n_air == 0)
        faults |= PC_FAULT_SENSOR;
    for (int i = 0; i < s->n_face && i < PC_MAX_FACE; i++) {
        if (s->face[i] == PC_NO_READING)
            faults |= PC_FAULT_SENSOR;
        else if (s->face[i] > c->cfg.face_max)
            faults |= PC_FAULT_FACE_HOT;
        else if (s->face[i] < c->cfg.face_min)
            faults |= PC_FAULT_FACE_COLD;
    }
    for (int i = 0; i < s->n_air && i < PC_MAX_AIR; i++) {
        if (s->air[i] == PC_NO_READING)
            faults |= PC_FAULT_SENSOR;
        else if (s->air[i] > c->cfg.air_max || s->air[i] < c->cfg.air_min)
            faults |= PC_FAULT_AIR_RANGE;
    }
    /* any doubt, or a temperature past its limit: zero duty (the modules never run at power
     * unattended or out of range); the flags say why */
    if (faults & (PC_FAULT_WATCHDOG | PC_FAULT_NO_HANDSHAKE | PC_FAULT_DISABLED | PC_FAULT_SENSOR |
                  PC_FAULT_AIR_RANGE | PC_FAULT_FACE_HOT | PC_FAULT_FACE_COLD | PC_FAULT_CONFIG))
        duty = 0;
    /* polarity dead time: a reversal passes through zero for dead_time_ms; going back to the
     * polarity last driven needs none */
    want = duty > 0 ? 1 : (duty < 0 ? -1 : 0);
    if (want != 0) {
        if (c->last_polarity != 0 && want != c->last_polarity) {
            if (c->polarity != 0) {              /* still driving the old polarity: stop */
                c->polarity = 0;
                c->polarity_since_ms = now_ms;
            }
            if (now_ms - c->polarity_since_ms < c->cfg.dead_time_ms) {
                faults |= PC_FAULT_DEAD_TIME;
                duty = 0;
            } else {
                c->polarity = c->last_polarity = want;
            }
        } else {
            c->polarity = c->last_polarity = want;
        }
    } else if (c->polarity != 0) {
        c->polarity = 0;
        c->polarity_since_ms = now_ms;
    }
    c->faults = faults;
    c->duty_applied = duty;
    return duty;
}

size_t pc_core_telemetry(pc_core *c, uint32_t now_ms, const pc_sensors *s, uint8_t *out,
                         size_t cap)
{
    uint8_t d[22 + 1 + 2 * PC_MAX_FACE + 1 + 2 * PC_MAX_AIR];
    size_t n = 22;
    uint32_t period = c->cfg.telemetry_period_ms;
    if (c->tx_started && (int32_t)(now_ms - c->last_tx_ms) < (int32_t)period)
        return 0;
    /* stay on the period's grid, so the caller's tick jitter does not accumulate into a slower
     * rate; (re)start the grid after a stall of two periods or more */
    if (c->tx_started && now_ms - c->last_tx_ms < 2u * period)
        c->last_tx_ms += period;
    else
        c->last_tx_ms = now_ms;
    c->tx_started = 1;
    wr32(d, now_ms);
    wr16(d + 4, (uint16_t)c->duty_applied);
    wr16(d + 6, c->faults);
    wr16(d + 8, s->humidity);
    wr32(d + 10, c->rx_ok);
    wr32(d + 14, c->rx_rejected);
    wr32(d + 18, c->rx_lost);
    d[n++] = s->n_face;
    for (int i = 0; i < s->n_face && i < PC_MAX_FACE; i++, n += 2)
        wr16(d + n, (uint16_t)s->face[i]);
    d[n++] = s->n_air;
    for (int i = 0; i < s->n_air && i < PC_MAX_AIR; i++, n += 2)
        wr16(d + n, (uint16_t)s->air[i]);
    return reply(c, PC_TELEMETRY, d, n, out, cap);
}

int16_t pc_ntc_centi(uint32_t adc_sum, uint16_t n, uint16_t fs, float v_ref, float v_min,
                     float v_max, float r_fixed, float r25, float beta)
{
    float v, r, t;
    if (n == 0 || fs == 0)
        return PC_NO_READING;
    v = (float)adc_sum / (float)n / (float)fs * v_ref;
    if (v < v_min || v > v_max)
        return PC_NO_READING;
    r = r_fixed * (v_ref / v - 1.0f);
    t = 1.0f / (1.0f / 298.15f + logf(r / r25) / beta) - 273.15f;
    return (int16_t)lrintf(t * 100.0f);
}

static int16_t ntc_at(float v, float v_ref, float r_fixed, float r25, float beta)
{
    float r = r_fixed * (v_ref / v - 1.0f);
    return (int16_t)lrintf((1.0f / (1.0f / 298.15f + logf(r / r25) / beta) - 273.15f) * 100.0f);
}

void pc_ntc_window(float v_ref, float v_min, float v_max, float r_fixed, float r25, float beta,
                   int16_t *lo, int16_t *hi)
{
    /* the NTC is at the top: a low voltage is a high resistance, a cold face */
    *lo = ntc_at(v_min, v_ref, r_fixed, r25, beta);
    *hi = ntc_at(v_max, v_ref, r_fixed, r25, beta);
}
