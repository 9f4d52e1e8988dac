/* Thin SHTC3 (I2C) and DS18B20 (OneWire) drivers for the ESP32 glue (ESP-IDF v5.2 i2c_master,
 * esp-idf-lib's onewire/ds18x20 components). Conversions and CRCs are the host-tested
 * core/sensor_codecs.c. */
#ifndef SENSORS_I2C_ONEWIRE_H
#define SENSORS_I2C_ONEWIRE_H
#include <stdint.h>

void sensors_init(void);
/* 0 on success; temperature in 0.01 degC, RH in 0.01 %RH. */
int shtc3_read(int16_t *t_centi, uint16_t *rh_centi);
/* Reads up to max probes (0.01 degC, PC_NO_READING on a CRC error); returns how many. */
int ds18b20_read_all(int16_t *t_centi, int max);
#endif
