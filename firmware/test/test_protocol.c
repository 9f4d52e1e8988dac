/* Host unit tests of the protocol core: golden frames (shared with the Python codec), byte-wise
 * streaming, resynchronisation, and a fuzz run of mutated frames and random streams. */
#include "../core/protocol.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int failures;
#define CHECK(cond, ...) do { if (!(cond)) { failures++; fprintf(stderr, "FAIL %s:%d: ", \
    __FILE__, __LINE__); fprintf(stderr, __VA_ARGS__); fputc('\n', stderr); } } while (0)

static size_t unhex(const char *s, uint8_t *out, size_t cap)
{
    size_t n = 0;
    if (strcmp(s, "-") == 0)
        return 0;
    while (s[0] && s[1] && n < cap) {
        unsigned v;
        if (sscanf(s, "%2x", &v) != 1)
            break;
        out[n++] = (uint8_t)v;
        s += 2;
    }
    return n;
}

static int feed_all(pc_decoder *d, const uint8_t *b, size_t n, pc_frame *frames, int max)
{
    int count = 0;
    pc_frame f;
    for (size_t i = 0; i < n; i++)
        if (pc_decoder_feed(d, b[i], &f) && count < max)
            frames[count++] = f;
    return count;
}

static uint32_t rng_state = 12345u;
static uint32_t rnd(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 17;
    rng_state ^= rng_state << 5;
    return rng_state;
}

static int golden(const char *path, uint8_t frames[][PC_MAX_FRAME], size_t *lens)
{
    char line[2048], name[64], data_hex[700], frame_hex[1400];
    unsigned type, seq, src, dst;
    int count = 0;
    FILE *fp = fopen(path, "r");
    CHECK(fp != NULL, "cannot open %s", path);
    if (!fp)
        return 0;
    while (fgets(line, sizeof line, fp)) {
        uint8_t data[PC_MAX_LEN], want[PC_MAX_FRAME], got[PC_MAX_FRAME];
        size_t data_len, want_len, got_len;
        pc_decoder d;
        pc_frame f[2];
        if (line[0] == '#' || sscanf(line, "%63s %u %u %u %u %699s %1399s", name, &type, &seq,
                                     &src, &dst, data_hex, frame_hex) != 7)
            continue;
        data_len = unhex(data_hex, data, sizeof data);
        want_len = unhex(frame_hex, want, sizeof want);
        got_len = pc_encode_frame(got, sizeof got, (uint8_t)src, (uint8_t)dst, (uint8_t)type,
                                  (uint16_t)seq, data, data_len);
        CHECK(got_len == want_len && memcmp(got, want, want_len) == 0,
              "%s: encoding differs from the golden frame", name);
        pc_decoder_init(&d);
        CHECK(feed_all(&d, want, want_len, f, 2) == 1, "%s: golden frame not decoded", name);
        CHECK(f[0].type == type && f[0].seq == seq && f[0].src == src && f[0].dst == dst &&
              f[0].data_len == data_len && memcmp(f[0].data, data, data_len) == 0,
              "%s: decoded fields differ", name);
        memcpy(frames[count], want, want_len);
        lens[count++] = want_len;
    }
    fclose(fp);
    CHECK(count >= 10, "only %d golden frames", count);
    return count;
}

int main(int argc, char **argv)
{
    static uint8_t frames[32][PC_MAX_FRAME];
    static uint8_t stream[1 << 16];
    size_t lens[32];
    const char *path = argc > 1 ? argv[1] : "test/golden_frames.txt";
    long iterations = argc > 2 ? atol(argv[2]) : 1000000L;
    int n = golden(path, frames, lens);
    pc_decoder d;
    pc_frame out[64];

    CHECK(pc_crc32((const uint8_t *)"123456789", 9) == 0xCBF43926u, "CRC-32 check value");

    /* garbage before, between and inside: every intact frame survives, the cut one is dropped */
    if (n >= 2) {
        size_t k = 0;
        const char junk[] = "\x01\x7d\x99garbage\x7e\x7e";
        memcpy(stream + k, junk, sizeof junk - 1); k += sizeof junk - 1;
        memcpy(stream + k, frames[0], lens[0]); k += lens[0];
        memcpy(stream + k, frames[1], lens[1] / 2); k += lens[1] / 2;   /* cut short */
        memcpy(stream + k, frames[1], lens[1]); k += lens[1];
        pc_decoder_init(&d);
        CHECK(feed_all(&d, stream, k, out, 64) == 2, "resynchronisation after garbage");
        CHECK(d.rejected >= 1, "the cut frame is counted as rejected");
    }

    /* fuzz: mutated valid frames must never decode to anything but the original frame */
    {
        long accepted_mutants = 0, corrupted = 0;
        for (long it = 0; it < iterations && n > 0; it++) {
            int g = (int)(rnd() % (uint32_t)n);
            size_t len = lens[g];
            uint8_t buf[PC_MAX_FRAME + 8];
            int m = 1 + (int)(rnd() % 4), got, same;
            pc_frame ref[1];
            memcpy(buf, frames[g], len);
            for (int j = 0; j < m; j++) {
                size_t at = 1 + rnd() % (len - 1);     /* keep the leading flag */
                switch (rnd() % 3) {
                case 0: buf[at] ^= (uint8_t)(1u + rnd() % 255u); break;   /* flip bits */
                case 1: buf[at] = (uint8_t)rnd(); break;                    /* replace */
                default:                                                     /* drop a byte */
                    memmove(buf + at, buf + at + 1, len - at - 1);
                    len--;
                    break;
                }
            }
            pc_decoder_init(&d);
            got = feed_all(&d, buf, len, out, 64);
            if (got == 0)
                continue;
            pc_decoder_init(&d);
            feed_all(&d, frames[g], lens[g], ref, 1);
            same = got == 1 && out[0].type == ref[0].type && out[0].seq == ref[0].seq &&
                   out[0].data_len == ref[0].data_len && out[0].src == ref[0].src &&
                   memcmp(out[0].data, ref[0].data, ref[0].data_len) == 0;
            if (same)
                accepted_mutants++;   /* a mutation that left the frame's meaning intact */
            else
                corrupted++;
        }
        CHECK(corrupted == 0, "%ld corrupted frames accepted in %ld mutations", corrupted,
              iterations);
        printf("fuzz: %ld mutated frames, %ld corrupted accepted, %ld equivalent accepted\n",
               iterations, corrupted, accepted_mutants);
    }

    /* random streams: no crash, bounded state, and only frames with a valid CRC come out */
    {
        long frames_out = 0;
        pc_decoder_init(&d);
        for (long it = 0; it < iterations / 64; it++) {
            pc_frame f;
            for (int j = 0; j < 64; j++) {
                uint8_t b = (uint8_t)rnd();
                if (rnd() % 16 == 0)
                    b = PC_FLAG;
                if (pc_decoder_feed(&d, b, &f))
                    frames_out++;
                CHECK(d.n <= PC_MAX_BODY, "decoder buffer bound");
            }
        }
        printf("random stream: %ld bytes, %ld frames accepted\n", (iterations / 64) * 64,
               frames_out);
        CHECK(frames_out == 0, "random bytes produced %ld frames", frames_out);
    }

    if (failures)
        fprintf(stderr, "%d failure(s)\n", failures);
    else
        printf("protocol: all tests passed (%d golden frames)\n", n);
    return failures ? 1 : 0;
}
