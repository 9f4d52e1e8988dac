# The reference the player will play from this sample on, if no command intervenes (a pause, a
# manual setpoint or a new profile changes it from the next sample): the preview the air loop's
# feedforward inverts (docs/tracking.md).
std_msgs/Header header        # stamp: this sample's time (the reference's stamp)
float64 step_s                # spacing of the values, s
float64[] temperature_c       # r(stamp + i * step_s), i = 0 .. n - 1, °C
