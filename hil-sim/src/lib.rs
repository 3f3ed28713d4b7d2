//! Hardware-in-the-loop simulation. Built out by the device-layer and control-loop issues.
