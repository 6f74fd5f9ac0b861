# Kinematics of the eight joints at one instant: angle (rad), angular velocity (rad/s)
# and angular acceleration (rad/s^2), in the joint order of docs/interfaces.md.
std_msgs/Header header
string[] joint_names
float64[] position
float64[] velocity
float64[] acceleration
