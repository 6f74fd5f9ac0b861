# Measured tension of each tendon and the amplifier command last applied to its motor.
std_msgs/Header header
string[] names
# Tendon tension (N); a tendon can only pull, so values are >= 0 up to sensor noise.
float64[] tension
# Amplifier input voltage (V) last applied to the motor of each tendon.
float64[] command
