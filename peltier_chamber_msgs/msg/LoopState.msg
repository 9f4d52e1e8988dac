# State of one loop of the cascade at one control sample (docs/controller.md).
# Published by air_loop (loop "C_T") and face_loop (loop "C_Dh" or "C_Dc", the active branch).
# Temperatures in degrees Celsius; the outer loop's output is a face reference in degrees Celsius,
# the inner loops' output is a signed duty fraction in [-1, 1] (+ heats).

std_msgs/Header header           # stamp: ROS time of the sample (sim time in simulation)

string loop                      # "C_T" (air -> face reference), "C_Dh" (heating) or "C_Dc" (cooling)
string branch                    # active inner branch: "heating" or "cooling"

float64 reference                # r: loop reference, degC
float64 measurement              # y: measured controlled variable, degC
float64 prediction               # y_hat: filtered Smith prediction used in the law, eq. (22), degC

float64 p_term                   # Kp*(lambda*r - y_hat), output units (degC or duty)
float64 i_term                   # integral state, output units (degC or duty)
float64 d_term                   # filtered derivative on (mu*r - y_hat), output units

float64 output_unclipped         # v = P + I + D before limits, output units
float64 output                   # u applied downstream after limits (and inner saturation), output units
bool saturated                   # true when the applied output differs from v
bool fault                       # true when this sample's measurement was non-finite or stale
string fault_reason              # empty when fault is false
