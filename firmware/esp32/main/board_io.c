/* See board_io.h. ESP-IDF v5.5 drivers: esp_driver_gpio, esp_driver_ledc, esp_driver_i2c
 * (i2c_master), esp_adc (oneshot + line-fitting calibration), and esp-idf-lib's onewire and
 * ds18x20 components (pinned in idf_component.yml). */
#include "board_io.h"

#include <stdbool.h>
#include <string.h>

#include "board.h"
#include "driver/gpio.h"
#include "driver/i2c_master.h"
#include "driver/ledc.h"
#include "ds18x20.h"
#include "esp_adc/adc_cali.h"
#include "esp_adc/adc_cali_scheme.h"
#include "esp_adc/adc_oneshot.h"
#include "sensors.h"

#define PWM_HZ 1000
#define PWM_RES LEDC_TIMER_12_BIT
#define PWM_MAX ((1u << 12) - 1u)
#define PWM_MODE LEDC_HIGH_SPEED_MODE
#define PWM_CHANNEL LEDC_CHANNEL_0
#define SHTC3_ADDR 0x70
#define I2C_TIMEOUT_MS 5
#define SHTC3_PERIOD_MS 1000u
#define ONEWIRE_RESCAN_MS 60000u

static const adc_channel_t ntc_channel[PC_BOARD_N_FACE] = {ADC_CHANNEL_6, ADC_CHANNEL_7};
static adc_oneshot_unit_handle_t adc;
static adc_cali_handle_t adc_cali;
static bool adc_ok, pwm_ok;
static i2c_master_dev_handle_t shtc3_dev;
static pc_shtc3 shtc3;
static pc_ds18b20 probes;

/* --- the bridge ------------------------------------------------------------------------------ */
void board_bridge_off(void)
{
    gpio_set_level(PIN_BRIDGE_HEAT, 0);
    gpio_set_level(PIN_BRIDGE_COOL, 0);
    if (pwm_ok)
        ledc_stop(PWM_MODE, PWM_CHANNEL, 0);
    gpio_set_level(PIN_BRIDGE_PWM, 0);     /* if LEDC never started, the pin is a plain GPIO */
}

void board_bridge(int16_t duty)
{
    uint32_t mag = (uint32_t)(duty < 0 ? -duty : duty);
    if (duty == 0 || !pwm_ok || mag > 10000u) {
        board_bridge_off();
        return;
    }
    /* the core has held 0 for the dead time before any reversal; the opposite pin goes low
     * before this one goes high, so the two polarity pins are never high together */
    gpio_set_level(duty > 0 ? PIN_BRIDGE_COOL : PIN_BRIDGE_HEAT, 0);
    gpio_set_level(duty > 0 ? PIN_BRIDGE_HEAT : PIN_BRIDGE_COOL, 1);
    if (ledc_set_duty(PWM_MODE, PWM_CHANNEL, mag * PWM_MAX / 10000u) != ESP_OK ||
        ledc_update_duty(PWM_MODE, PWM_CHANNEL) != ESP_OK)
        board_bridge_off();
}

static esp_err_t bridge_init(void)
{
    gpio_config_t out = {.pin_bit_mask = (1ULL << PIN_BRIDGE_PWM) | (1ULL << PIN_BRIDGE_HEAT) |
                                         (1ULL << PIN_BRIDGE_COOL),
                         .mode = GPIO_MODE_OUTPUT, .pull_up_en = GPIO_PULLUP_DISABLE,
                         .pull_down_en = GPIO_PULLDOWN_ENABLE, .intr_type = GPIO_INTR_DISABLE};
    ledc_timer_config_t timer = {.speed_mode = PWM_MODE, .duty_resolution = PWM_RES,
                                 .timer_num = LEDC_TIMER_0, .freq_hz = PWM_HZ,
                                 .clk_cfg = LEDC_AUTO_CLK};
    ledc_channel_config_t ch = {.gpio_num = PIN_BRIDGE_PWM, .speed_mode = PWM_MODE,
                                .channel = PWM_CHANNEL, .intr_type = LEDC_INTR_DISABLE,
                                .timer_sel = LEDC_TIMER_0, .duty = 0, .hpoint = 0};
    esp_err_t err;
    /* output latches low before the pins become outputs: no glitch at boot */
    gpio_set_level(PIN_BRIDGE_PWM, 0);
    gpio_set_level(PIN_BRIDGE_HEAT, 0);
    gpio_set_level(PIN_BRIDGE_COOL, 0);
    err = gpio_config(&out);
    if (err != ESP_OK)
        return err;
    err = ledc_timer_config(&timer);
    if (err == ESP_OK)
        err = ledc_channel_config(&ch);
    pwm_ok = err == ESP_OK;
    board_bridge_off();
    return err;
}

/* --- SHTC3 over i2c_master ------------------------------------------------------------------ */
static int i2c_write(void *ctx, const uint8_t *data, size_t n)
{
    (void)ctx;
    return shtc3_dev && i2c_master_transmit(shtc3_dev, data, n, I2C_TIMEOUT_MS) == ESP_OK ? 0
                                                                                         : -1;
}

static int i2c_read(void *ctx, uint8_t *data, size_t n)
{
    (void)ctx;
    return shtc3_dev && i2c_master_receive(shtc3_dev, data, n, I2C_TIMEOUT_MS) == ESP_OK ? 0
                                                                                         : -1;
}

static const pc_i2c_io shtc3_io = {i2c_write, i2c_read, NULL};

static esp_err_t i2c_init(void)
{
    i2c_master_bus_handle_t bus;
    i2c_master_bus_config_t bus_cfg = {.i2c_port = I2C_NUM_0, .sda_io_num = PIN_I2C_SDA,
                                       .scl_io_num = PIN_I2C_SCL,
                                       .clk_source = I2C_CLK_SRC_DEFAULT,
                                       .glitch_ignore_cnt = 7,
                                       .flags.enable_internal_pullup = false};
    i2c_device_config_t dev = {.dev_addr_length = I2C_ADDR_BIT_LEN_7,
                               .device_address = SHTC3_ADDR, .scl_speed_hz = 100000};
    esp_err_t err = i2c_new_master_bus(&bus_cfg, &bus);
    if (err == ESP_OK)
        err = i2c_master_bus_add_device(bus, &dev, &shtc3_dev);
    if (err != ESP_OK)
        shtc3_dev = NULL;                 /* every read fails: the SHTC3 is a sensor fault */
    return err;
}

/* --- DS18B20 over esp-idf-lib's onewire / ds18x20 ------------------------------------------- */
static int ow_search(void *ctx, uint64_t *addr, int max)
{
    size_t found = 0;
    (void)ctx;
    if (ds18x20_scan_devices((gpio_num_t)PIN_ONEWIRE, addr, (size_t)max, &found) != ESP_OK)
        return -1;
    return found < (size_t)max ? (int)found : max;
}

static int ow_convert(void *ctx)
{
    (void)ctx;
    /* externally powered probes (3 wires): no strong pull-up wait; the state machine waits */
    return ds18x20_measure((gpio_num_t)PIN_ONEWIRE, DS18X20_ANY, false) == ESP_OK ? 0 : -1;
}

static int ow_read(void *ctx, uint64_t addr, uint8_t pad[9])
{
    (void)ctx;
    return ds18x20_read_scratchpad((gpio_num_t)PIN_ONEWIRE, addr, pad) == ESP_OK ? 0 : -1;
}

static const pc_onewire_io probe_io = {ow_search, ow_convert, ow_read, NULL};

/* --- NTCs on ADC1 --------------------------------------------------------------------------- */
static esp_err_t adc_init(void)
{
    adc_oneshot_unit_init_cfg_t unit = {.unit_id = ADC_UNIT_1, .ulp_mode = ADC_ULP_MODE_DISABLE};
    adc_oneshot_chan_cfg_t chan = {.atten = ADC_ATTEN_DB_12, .bitwidth = ADC_BITWIDTH_12};
    adc_cali_line_fitting_config_t cali = {.unit_id = ADC_UNIT_1, .atten = ADC_ATTEN_DB_12,
                                           .bitwidth = ADC_BITWIDTH_12, .default_vref = 1100};
    esp_err_t err = adc_oneshot_new_unit(&unit, &adc);
    for (int i = 0; i < PC_BOARD_N_FACE && err == ESP_OK; i++)
        err = adc_oneshot_config_channel(adc, ntc_channel[i], &chan);
    if (err == ESP_OK)
        err = adc_cali_create_scheme_line_fitting(&cali, &adc_cali);
    adc_ok = err == ESP_OK;               /* else every face reads "no reading": a fault */
    return err;
}

/* PC_ADC_SAMPLES calibrated conversions in mV; any read error is "no reading" */
static int16_t read_ntc(adc_channel_t ch)
{
    uint32_t sum_mv = 0;
    if (!adc_ok)
        return PC_NO_READING;
    for (unsigned k = 0; k < PC_ADC_SAMPLES; k++) {
        int raw = 0, mv = 0;
        if (adc_oneshot_read(adc, ch, &raw) != ESP_OK ||
            adc_cali_raw_to_voltage(adc_cali, raw, &mv) != ESP_OK || mv < 0)
            return PC_NO_READING;
        sum_mv += (uint32_t)mv;
    }
    /* full scale 3300 mV = v_ref: v = mean mV / 1000 */
    return pc_ntc_centi(sum_mv, PC_ADC_SAMPLES, 3300u, PC_NTC_VREF_V, PC_NTC_VMIN_V,
                        PC_NTC_VMAX_V, PC_NTC_RFIXED_OHM, PC_NTC_R25_OHM, PC_NTC_BETA_K);
}

/* --- the board ------------------------------------------------------------------------------ */
esp_err_t board_init(uint32_t now_ms)
{
    esp_err_t first = bridge_init(), err;
    err = adc_init();
    if (first == ESP_OK)
        first = err;
    err = i2c_init();
    if (first == ESP_OK)
        first = err;
    pc_shtc3_init(&shtc3, now_ms, SHTC3_PERIOD_MS, PC_SENSOR_MAX_MISSES);
    pc_ds18b20_init(&probes, now_ms, PC_BOARD_N_DS18B20, ONEWIRE_RESCAN_MS,
                    PC_SENSOR_MAX_MISSES);
    return first;
}

void board_sensors(uint32_t now_ms, pc_sensors *s)
{
    static unsigned turn;
    memset(s, 0, sizeof *s);
    /* one digital bus transaction per tick, alternating the two buses */
    if (turn++ & 1u)
        pc_ds18b20_poll(&probes, now_ms, &probe_io);
    else
        pc_shtc3_poll(&shtc3, now_ms, &shtc3_io);
    s->n_face = PC_BOARD_N_FACE;
    for (int i = 0; i < PC_BOARD_N_FACE; i++)
        s->face[i] = read_ntc(ntc_channel[i]);
    s->n_air = 1 + PC_BOARD_N_DS18B20;
    s->air[0] = shtc3.t_centi;
    s->humidity = shtc3.rh_centi;
    for (int i = 0; i < PC_BOARD_N_DS18B20; i++)
        s->air[1 + i] = probes.t_centi[i];
}
