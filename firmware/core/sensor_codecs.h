/* Sensor data conversions of the chamber's digital sensors (portable, host-tested). */
#ifndef PC_SENSOR_CODECS_H
#define PC_SENSOR_CODECS_H

#include <stdint.h>

/* Sensirion CRC-8 (poly 0x31, init 0xFF): CRC of {0xBE, 0xEF} is 0x92. */
uint8_t pc_shtc3_crc8(const uint8_t *data, int len);
/* SHTC3 "T first" read-out (6 bytes: T msb, lsb, crc, RH msb, lsb, crc) -> 0.01 degC and
 * 0.01 %RH; returns 0, or -1 on a CRC error (the reading is then unusable). */
int pc_shtc3_decode(const uint8_t raw[6], int16_t *t_centi, uint16_t *rh_centi);
/* DS18B20 scratchpad temperature (12-bit, 1/16 degC) -> 0.01 degC; 0x0550 (85.0 degC, the
 * power-on value) counts as no reading. */
int16_t pc_ds18b20_centi(uint16_t raw);
/* Maxim/Dallas CRC-8 of a DS18B20 scratchpad (poly 0x8C reflected): 0 over all 9 bytes. */
uint8_t pc_onewire_crc8(const uint8_t *data, int len);

#endif
