# 12 joint torques, leg-major (FL, BL, FR, BR x abad, hip, knee), observer sign convention
Header header
float64[] joint_torques
