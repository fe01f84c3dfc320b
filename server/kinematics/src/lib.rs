//! Robot kinematics on a URDF (issue 5). Pure: parses a URDF string, no I/O.
#![warn(missing_docs)]
