"""The simulation bench: a MuJoCo Spirit 40 trotting into entanglements, logged as Quad-SDK.

It supplies the ground truth that hardware logs cannot: the true parameters, the obstacle-only
external joint torques and the obstacle contacts.
"""
