Header header
quad_msgs/LegCommand[] leg_commands
