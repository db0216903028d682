"""can layer of wheelchair_control (see the package docstring)."""
