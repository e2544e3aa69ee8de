"""The FMI host side: the only package that touches fmpy (and its internals)."""
