Header header
uint32 traj_index
quad_msgs/FootState[] feet
