/* The chamber board's hardware for the portable core (classic ESP32, ESP-IDF v5.5): the
 * H-bridge, the face NTCs on ADC1, the SHTC3 on I2C and the DS18B20s on 1-Wire. The pins and
 * the wiring are firmware/README.md; every decision is the core's (../../core). */
#ifndef BOARD_IO_H
#define BOARD_IO_H

#include <stdint.h>

#include "chamber_core.h"
#include "esp_err.h"

#define PIN_BRIDGE_PWM 25     /* H-bridge enable, LEDC 1 kHz */
#define PIN_BRIDGE_HEAT 26    /* polarity: heating (IN1) */
#define PIN_BRIDGE_COOL 27    /* polarity: cooling (IN2) */
#define PIN_I2C_SDA 21
#define PIN_I2C_SCL 22
#define PIN_ONEWIRE 4
#define PIN_NTC_FACE1 34      /* ADC1 channel 6 */
#define PIN_NTC_FACE2 35      /* ADC1 channel 7 */

/* The bridge pins low and the PWM at 0 first, then the rest; returns the first error. The
 * bridge is off whatever fails. */
esp_err_t board_init(uint32_t now_ms);
/* Drive the bridge: 0.01 % of full scale, + heats; 0 is both polarity pins low and no PWM. */
void board_bridge(int16_t duty);
/* Both polarity pins low and the PWM stopped, from any task (no lock; idempotent). */
void board_bridge_off(void);
/* One poll of the sensor state machines and the NTCs: at most one bus transaction. */
void board_sensors(uint32_t now_ms, pc_sensors *s);

#endif
