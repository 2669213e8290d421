# Schema used before Dec 2022: one wrench per leg, joint torques in torque.x/y/z
Header header
geometry_msgs/Wrench[] body_wrenches
