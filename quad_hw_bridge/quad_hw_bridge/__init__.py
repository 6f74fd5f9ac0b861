"""Robot link over ZeroMQ: DAQ-side server, ROS-side bridge, PI tendon tension controller."""
