"""Studies on top of the master: STW vs DO-STW comparison, campaigns (sweep), third-party cross-checks."""
