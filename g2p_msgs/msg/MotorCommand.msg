# Amplifier input voltage (V) of each of the 12 motors, in the tendon order of the contract.
std_msgs/Header header
float64[] voltage
