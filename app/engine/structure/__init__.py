"""Structure: beam finite elements, the rig under PD control, modal form and reduction, calibration."""
