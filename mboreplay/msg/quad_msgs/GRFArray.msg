Header header
geometry_msgs/Vector3[] vectors
geometry_msgs/Point[] points
bool[] contact_states
uint32 traj_index
