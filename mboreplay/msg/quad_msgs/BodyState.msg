Header header
uint32 traj_index
geometry_msgs/Pose pose
geometry_msgs/Twist twist
