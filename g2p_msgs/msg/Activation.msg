# Desired tendon activations: each 0..1 of that tendon's maximal tension, 12 values in
# the tendon order of docs/interfaces.md.
uint8 IDLE=0
uint8 BABBLE=1
uint8 REFINE=2
uint8 REPLAY=3

std_msgs/Header header
float64[] activation
uint8 mode
uint32 trial
