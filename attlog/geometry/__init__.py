"""Rotation primitives of attlog (docs/conventions.md): Hamilton scalar-first quaternions
(``quaternion``) and aerospace ZYX Euler angles (``euler``).

The bottom layer with ``types``, ``errors``, ``conventions``, ``timebase`` and ``atomic``: it
imports numpy and its own modules only, so that every other package (io, calibration,
estimation, report, simulation) can use it without importing one another.
"""
