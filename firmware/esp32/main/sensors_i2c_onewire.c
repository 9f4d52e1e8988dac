#include "sensors_i2c_onewire.h"

#include "driver/i2c_master.h"
#include "ds18x20.h"           /* esp-idf-lib */
#include "freertos/FreeRTOS.h"
#include "freertos/task.h"

#include "chamber_core.h"
#include "sensor_codecs.h"

#define PIN_SDA 21
#define PIN_SCL 22
#define PIN_ONEWIRE 4
#define SHTC3_ADDR 0x70
#define MAX_PROBES 3

static i2c_master_dev_handle_t shtc3;
static onewire_addr_t probes[MAX_PROBES];
static size_t n_probes;

void sensors_init(void)
{
    i2c_master_bus_handle_t bus;
    i2c_master_bus_config_t bus_cfg = {.i2c_port = 0, .sda_io_num = PIN_SDA, .scl_io_num = PIN_SCL,
                                       .clk_source = I2C_CLK_SRC_DEFAULT,
                                       .flags.enable_internal_pullup = true};
    i2c_device_config_t dev = {.dev_addr_length = I2C_ADDR_BIT_LEN_7, .device_address = SHTC3_ADDR,
                               .scl_speed_hz = 100000};
    i2c_new_master_bus(&bus_cfg, &bus);
    i2c_master_bus_add_device(bus, &dev, &shtc3);
    ds18x20_scan_devices(PIN_ONEWIRE, probes, MAX_PROBES, &n_probes);
}

int shtc3_read(int16_t *t_centi, uint16_t *rh_centi)
{
    const uint8_t wake[2] = {0x35, 0x17}, measure[2] = {0x78, 0x66}, sleep_cmd[2] = {0xB0, 0x98};
    uint8_t raw[6];
    if (i2c_master_transmit(shtc3, wake, 2, 10) != ESP_OK)
        return -1;
    vTaskDelay(pdMS_TO_TICKS(1));
    if (i2c_master_transmit(shtc3, measure, 2, 10) != ESP_OK)
        return -1;
    vTaskDelay(pdMS_TO_TICKS(13));                /* normal mode: 12.1 ms max */
    if (i2c_master_receive(shtc3, raw, 6, 10) != ESP_OK)
        return -1;
    i2c_master_transmit(shtc3, sleep_cmd, 2, 10);
    return pc_shtc3_decode(raw, t_centi, rh_centi);
}

int ds18b20_read_all(int16_t *t_centi, int max)
{
    /* conversion started here is read next call (750 ms at 12 bit): the DS18B20 model's delay */
    static int started;
    int n = (int)n_probes < max ? (int)n_probes : max;
    for (int i = 0; i < n; i++) {
        int16_t raw;
        t_centi[i] = started && ds18b20_read_temp(PIN_ONEWIRE, probes[i], &raw) == ESP_OK
                     ? pc_ds18b20_centi((uint16_t)raw) : PC_NO_READING;
    }
    ds18x20_measure(PIN_ONEWIRE, DS18X20_ANY, false);
    started = 1;
    return n;
}
