//! The docking-station service. Built out by the log/dock and recognition issues.
