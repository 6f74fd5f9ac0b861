# Amplifier input voltage (V) of each of the 12 motors, in the tendon order (g2p_common.names).
std_msgs/Header header
float64[] voltage
