idf_component_register(SRCS "main.c" "sensors_i2c_onewire.c" "../../core/protocol.c"
                            "../../core/chamber_core.c" "../../core/sensor_codecs.c"
                       INCLUDE_DIRS "." "../../core"
                       REQUIRES driver esp_adc esp_timer ds18x20)
