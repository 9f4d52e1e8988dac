idf_component_register(SRCS "main.c" "board_io.c" "../../core/protocol.c"
                            "../../core/chamber_core.c" "../../core/sensor_codecs.c"
                            "../../core/sensors.c"
                       INCLUDE_DIRS "." "../../core"
                       REQUIRES esp_driver_gpio esp_driver_ledc esp_driver_uart esp_driver_i2c
                                esp_adc esp_timer esp_system freertos)
