#include "sensor_codecs.h"

#include "chamber_core.h"

uint8_t pc_shtc3_crc8(const uint8_t *data, int len)
{
    uint8_t crc = 0xFF;
    for (int i = 0; i < len; i++) {
        crc ^= data[i];
        for (int k = 0; k < 8; k++)
            crc = (uint8_t)((crc & 0x80u) ? ((unsigned)crc << 1) ^ 0x31u : (unsigned)crc << 1);
    }
    return crc;
}

int pc_shtc3_decode(const uint8_t raw[6], int16_t *t_centi, uint16_t *rh_centi)
{
    uint32_t t, rh;
    if (pc_shtc3_crc8(raw, 2) != raw[2] || pc_shtc3_crc8(raw + 3, 2) != raw[5])
        return -1;
    t = (uint32_t)(raw[0] << 8 | raw[1]);
    rh = (uint32_t)(raw[3] << 8 | raw[4]);
    /* T = -45 + 175 * raw / 2^16 degC, RH = 100 * raw / 2^16 % (datasheet), rounded */
    *t_centi = (int16_t)(-4500 + (int32_t)((17500u * t + 32768u) >> 16));
    *rh_centi = (uint16_t)((10000u * rh + 32768u) >> 16);
    return 0;
}

int16_t pc_ds18b20_centi(uint16_t raw)
{
    int32_t v = (int16_t)raw;                 /* two's complement, 1/16 degC */
    if (raw == 0x0550u)
        return PC_NO_READING;
    return (int16_t)((v * 100 + (v >= 0 ? 8 : -8)) / 16);
}

uint8_t pc_onewire_crc8(const uint8_t *data, int len)
{
    uint8_t crc = 0;
    for (int i = 0; i < len; i++) {
        uint8_t b = data[i];
        for (int k = 0; k < 8; k++) {
            uint8_t mix = (uint8_t)((crc ^ b) & 1u);
            crc >>= 1;
            if (mix)
                crc ^= 0x8Cu;
            b >>= 1;
        }
    }
    return crc;
}
