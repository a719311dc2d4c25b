"""Pure mathematics of GPI observer-based control: no I/O, no clocks, no globals.

Every function that advances in time takes the step `dt` (s) explicitly.
"""
