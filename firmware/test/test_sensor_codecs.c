/* Datasheet examples of the sensor conversions. */
#include "../core/chamber_core.h"
#include "../core/sensor_codecs.h"

#include <stdio.h>

static int failures;
#define CHECK(cond, ...) do { if (!(cond)) { failures++; fprintf(stderr, "FAIL %s:%d: ", \
    __FILE__, __LINE__); fprintf(stderr, __VA_ARGS__); fputc('\n', stderr); } } while (0)

int main(void)
{
    const uint8_t beef[2] = {0xBE, 0xEF};
    uint8_t raw[6] = {0x66, 0x66, 0, 0x80, 0x00, 0};
    int16_t t;
    uint16_t rh;
    /* a scratchpad from the DS18B20 datasheet family: +25.0625 degC, CRC over 8 bytes */
    uint8_t pad[9] = {0x91, 0x01, 0x4B, 0x46, 0x7F, 0xFF, 0x0F, 0x10, 0};
    CHECK(pc_shtc3_crc8(beef, 2) == 0x92, "Sensirion CRC example 0xBEEF -> 0x92");
    raw[2] = pc_shtc3_crc8(raw, 2);
    raw[5] = pc_shtc3_crc8(raw + 3, 2);
    CHECK(pc_shtc3_decode(raw, &t, &rh) == 0, "valid read-out");
    /* 0x6666 -> -45 + 175 * 0.4 = 25.00 degC; 0x8000 -> 50.00 %RH */
    CHECK(t == 2500 && rh == 5000, "SHTC3 conversion: %d, %u", t, rh);
    raw[1] ^= 1u;
    CHECK(pc_shtc3_decode(raw, &t, &rh) == -1, "CRC error refused");
    CHECK(pc_ds18b20_centi(0x0191) == 2506, "DS18B20 +25.0625 -> %d", pc_ds18b20_centi(0x0191));
    CHECK(pc_ds18b20_centi(0xFF5E) == -1013, "DS18B20 -10.125 -> %d", pc_ds18b20_centi(0xFF5E));
    CHECK(pc_ds18b20_centi(0x0550) == PC_NO_READING, "85 degC power-on value is no reading");
    pad[8] = pc_onewire_crc8(pad, 8);
    CHECK(pc_onewire_crc8(pad, 9) == 0, "scratchpad CRC closes to 0");
    if (failures)
        fprintf(stderr, "%d failure(s)\n", failures);
    else
        printf("sensor codecs: all tests passed\n");
    return failures ? 1 : 0;
}
