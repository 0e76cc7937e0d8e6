"""Kinematics: parameter pytrees, the manipulator contract, Newton's root with its implicit
derivative, rotations, small linear algebra, and forward and inverse kinematics over the
workspace."""
