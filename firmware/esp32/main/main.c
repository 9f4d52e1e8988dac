/* ESP32 glue (classic ESP32, ESP-IDF v5.5): the control task around the portable core.
 *
 * UART0 (the DevKitC's USB-UART bridge, /dev/ttyUSB0 on the host) carries the binary protocol
 * (firmware/PROTOCOL.md) at 115200 8N1; the console and every log are off (sdkconfig.defaults),
 * so nothing else is written to it. The control task runs every CONTROL_PERIOD_MS on core 1:
 * received bytes -> core, one sensor poll, core step -> bridge, telemetry. Every decision is the
 * core's (../../core).
 *
 * Independent stops (firmware/README.md, "Fail-safes"):
 *  - the task watchdog watches the control task and panics (1 s, sdkconfig.defaults); a panic,
 *    a watchdog reset and a brown-out reset put every pin back to an input, and the pull-downs
 *    of the wiring hold the bridge off through the reset and the boot;
 *  - a guard timer on the esp_timer task (core 0) stops the bridge when the control task has
 *    not completed a tick for GUARD_STALE_MS (a stall shorter than the task watchdog: LEDC
 *    would otherwise keep the last duty);
 *  - a shutdown handler stops the bridge on every esp_restart(). */
#include <stdint.h>

#include "board.h"
#include "board_io.h"
#include "chamber_core.h"
#include "driver/uart.h"
#include "esp_attr.h"
#include "esp_err.h"
#include "esp_system.h"
#include "esp_task_wdt.h"
#include "esp_timer.h"
#include "freertos/FreeRTOS.h"
#include "freertos/task.h"

#define LINK_UART UART_NUM_0
#define LINK_BAUD 115200
#define CONTROL_PERIOD_MS 10
#define GUARD_PERIOD_MS 20
#define GUARD_STALE_MS 100

_Static_assert(pdMS_TO_TICKS(CONTROL_PERIOD_MS) >= 1,
               "the control period must be at least one FreeRTOS tick");

static pc_core core;
static volatile uint32_t loop_done_ms;     /* written by the control task, read by the guard */

static uint32_t now_ms(void) { return (uint32_t)(esp_timer_get_time() / 1000); }

static void guard(void *arg)
{
    (void)arg;
    if ((int32_t)(now_ms() - loop_done_ms) > GUARD_STALE_MS)
        board_bridge_off();
}

static void link_write(const uint8_t *tx, size_t n)
{
    if (n)
        (void)uart_write_bytes(LINK_UART, tx, n);   /* a full buffer drops telemetry, not control */
}

static void control_task(void *arg)
{
    static uint8_t rx[256], tx[PC_MAX_FRAME];
    TickType_t wake = xTaskGetTickCount();
    (void)arg;
    ESP_ERROR_CHECK(esp_task_wdt_add(NULL));
    for (;;) {
        pc_sensors s;
        size_t tx_len;
        uint32_t t = now_ms();
        int n = uart_read_bytes(LINK_UART, rx, sizeof rx, 0);
        for (int i = 0; i < n; i++) {
            pc_core_rx_byte(&core, rx[i], t, tx, sizeof tx, &tx_len);
            link_write(tx, tx_len);
        }
        board_sensors(t, &s);
        board_bridge(pc_core_step(&core, t, &s));
        tx_len = pc_core_telemetry(&core, t, &s, tx, sizeof tx);
        link_write(tx, tx_len);
        loop_done_ms = now_ms();
        ESP_ERROR_CHECK(esp_task_wdt_reset());
        vTaskDelayUntil(&wake, pdMS_TO_TICKS(CONTROL_PERIOD_MS));
    }
}

void app_main(void)
{
    uart_config_t link = {.baud_rate = LINK_BAUD, .data_bits = UART_DATA_8_BITS,
                          .parity = UART_PARITY_DISABLE, .stop_bits = UART_STOP_BITS_1,
                          .flow_ctrl = UART_HW_FLOWCTRL_DISABLE,
                          .source_clk = UART_SCLK_DEFAULT};
    esp_timer_create_args_t guard_args = {.callback = guard, .name = "bridge guard",
                                          .dispatch_method = ESP_TIMER_TASK};
    esp_timer_handle_t guard_timer;
    pc_readable readable = pc_board_readable();
    uint32_t t = now_ms();
    esp_err_t board_err;

    /* the bridge is off before anything else; a board error leaves it off and shows as sensor
     * faults in telemetry (the core zeroes the duty), so the host can say what is wrong */
    board_err = board_init(t);
    ESP_ERROR_CHECK(esp_register_shutdown_handler(board_bridge_off));
    ESP_ERROR_CHECK(uart_driver_install(LINK_UART, 1024, 1024, 0, NULL, 0));
    ESP_ERROR_CHECK(uart_param_config(LINK_UART, &link));
    ESP_ERROR_CHECK(uart_set_pin(LINK_UART, UART_PIN_NO_CHANGE, UART_PIN_NO_CHANGE,
                                 UART_PIN_NO_CHANGE, UART_PIN_NO_CHANGE));
    pc_core_init(&core, t, &readable);
    if (board_err != ESP_OK)
        pc_core_board_fault(&core);
    loop_done_ms = t;
    ESP_ERROR_CHECK(esp_timer_create(&guard_args, &guard_timer));
    ESP_ERROR_CHECK(esp_timer_start_periodic(guard_timer, GUARD_PERIOD_MS * 1000));
    /* core 1, above the other application tasks; the task watchdog panics if it stalls */
    if (xTaskCreatePinnedToCore(control_task, "control", 4096, NULL, configMAX_PRIORITIES - 2,
                                NULL, 1) != pdPASS)
        esp_restart();
}
