# ESP-IDF v5.5 project for the classic ESP32 (idf.py set-target esp32 build flash monitor).
# The esp-idf-lib components (onewire, ds18x20) come from the ESP Component Registry, pinned in
# main/idf_component.yml.
cmake_minimum_required(VERSION 3.16)
include($ENV{IDF_PATH}/tools/cmake/project.cmake)
project(peltier_chamber_firmware)
