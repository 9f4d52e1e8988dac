# ESP-IDF v5.2 project (idf.py build); needs esp-idf-lib's onewire and ds18x20 components.
cmake_minimum_required(VERSION 3.16)
set(EXTRA_COMPONENT_DIRS $ENV{ESP_IDF_LIB_PATH}/components)
include($ENV{IDF_PATH}/tools/cmake/project.cmake)
project(peltier_chamber_firmware)
