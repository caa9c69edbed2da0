"""The robot as data: parameters and presets (eqs. 1-18's coefficients), the state vector's layout,
physical validity checks and the URDF. ROS-free."""
