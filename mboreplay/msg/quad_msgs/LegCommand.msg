Header header
quad_msgs/MotorCommand[] motor_commands
