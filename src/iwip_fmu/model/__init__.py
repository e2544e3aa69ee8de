"""The model layer: pure physics and control laws, stdlib only (no FMI, no numpy).

Parameters (Table I), plant (eq. 12), STW controller (eqs. 8-10, 13-28), disturbance
observer (eqs. 29-33), events, and the monolithic reference loop.
"""
