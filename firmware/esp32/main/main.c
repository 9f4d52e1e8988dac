/* ESP32 glue (ESP-IDF v5.2, not built here): the hardware behind the portable core.
 * LEDC PWM at 1 kHz on the H-bridge enable with two direction pins, the NTCs on ADC1 (oneshot,
 * 11 dB, 16 conversions averaged), SHTC3 on I2C, DS18B20 on OneWire (esp-idf-lib's ds18x20
 * component), USB serial (USB-Serial/JTAG). Everything that decides anything is in ../../core. */
#include <string.h>

#include "driver/gpio.h"
#include "driver/ledc.h"
#include "driver/usb_serial_jtag.h"
#include "esp_adc/adc_oneshot.h"
#include "esp_timer.h"
#include "freertos/FreeRTOS.h"
#include "freertos/task.h"

#include "chamber_core.h"
#include "sensors_i2c_onewire.h"   /* shtc3_read(), ds18b20_read_all(): thin drivers */

#define PIN_PWM 25
#define PIN_DIR_HEAT 26
#define PIN_DIR_COOL 27
#define PWM_HZ 1000
#define PWM_BITS LEDC_TIMER_12_BIT
#define NTC_CHANNELS 2
static const adc_channel_t ntc_channel[NTC_CHANNELS] = {ADC_CHANNEL_6, ADC_CHANNEL_7};

static pc_core core;
static adc_oneshot_unit_handle_t adc;

static uint32_t now_ms(void) { return (uint32_t)(esp_timer_get_time() / 1000); }

static void bridge(int16_t duty)
{
    /* direction pins first, both low while switching: the core already held 0 for the dead time */
    uint32_t level = (uint32_t)((duty < 0 ? -duty : duty) * ((1 << 12) - 1) / 10000);
    gpio_set_level(PIN_DIR_HEAT, 0);
    gpio_set_level(PIN_DIR_COOL, 0);
    ledc_set_duty(LEDC_LOW_SPEED_MODE, LEDC_CHANNEL_0, duty == 0 ? 0 : level);
    ledc_update_duty(LEDC_LOW_SPEED_MODE, LEDC_CHANNEL_0);
    if (duty > 0)
        gpio_set_level(PIN_DIR_HEAT, 1);
    else if (duty < 0)
        gpio_set_level(PIN_DIR_COOL, 1);
}

static void read_sensors(pc_sensors *s)
{
    s->n_face = NTC_CHANNELS;
    for (int i = 0; i < NTC_CHANNELS; i++) {
        uint32_t sum = 0;
        int raw;
        for (int k = 0; k < 16; k++) {
            adc_oneshot_read(adc, ntc_channel[i], &raw);
            sum += (uint32_t)raw;
        }
        s->face[i] = pc_ntc_centi(sum, 16, 4095, 3.3f, 0.15f, 2.45f, 5100.0f, 10000.0f, 3950.0f);
    }
    s->n_air = 1 + ds18b20_read_all(&s->air[1], PC_MAX_AIR - 1);   /* centi-degC */
    if (shtc3_read(&s->air[0], &s->humidity) != 0) {
        s->air[0] = PC_NO_READING;
        s->humidity = 0xFFFF;
    }
}

void app_main(void)
{
    ledc_timer_config_t timer = {.speed_mode = LEDC_LOW_SPEED_MODE, .duty_resolution = PWM_BITS,
                                 .timer_num = LEDC_TIMER_0, .freq_hz = PWM_HZ,
                                 .clk_cfg = LEDC_AUTO_CLK};
    ledc_channel_config_t ch = {.gpio_num = PIN_PWM, .speed_mode = LEDC_LOW_SPEED_MODE,
                                .channel = LEDC_CHANNEL_0, .timer_sel = LEDC_TIMER_0, .duty = 0};
    adc_oneshot_unit_init_cfg_t unit = {.unit_id = ADC_UNIT_1};
    adc_oneshot_chan_cfg_t chan = {.atten = ADC_ATTEN_DB_12, .bitwidth = ADC_BITWIDTH_12};
    usb_serial_jtag_driver_config_t usb = USB_SERIAL_JTAG_DRIVER_CONFIG_DEFAULT();
    gpio_set_direction(PIN_DIR_HEAT, GPIO_MODE_OUTPUT);
    gpio_set_direction(PIN_DIR_COOL, GPIO_MODE_OUTPUT);
    ledc_timer_config(&timer);
    ledc_channel_config(&ch);
    adc_oneshot_new_unit(&unit, &adc);
    for (int i = 0; i < NTC_CHANNELS; i++)
        adc_oneshot_config_channel(adc, ntc_channel[i], &chan);
    usb_serial_jtag_driver_install(&usb);
    sensors_init();
    pc_core_init(&core, now_ms());
    bridge(0);

    for (;;) {                                  /* 10 ms tick */
        static uint8_t rx[256], tx[PC_MAX_FRAME];
        pc_sensors s;
        size_t tx_len;
        int n = usb_serial_jtag_read_bytes(rx, sizeof rx, 0);
        uint32_t t = now_ms();
        for (int i = 0; i < n; i++) {
            pc_core_rx_byte(&core, rx[i], t, tx, sizeof tx, &tx_len);
            if (tx_len)
                usb_serial_jtag_write_bytes(tx, tx_len, 0);
        }
        read_sensors(&s);
        bridge(pc_core_step(&core, t, &s));     /* every decision is the core's */
        tx_len = pc_core_telemetry(&core, t, &s, tx, sizeof tx);
        if (tx_len)
            usb_serial_jtag_write_bytes(tx, tx_len, 0);
        vTaskDelay(pdMS_TO_TICKS(10));
    }
}
