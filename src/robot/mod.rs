//! Rigid-body model of a serial chain read from URDF: kinematics, inverse dynamics and derivatives.
