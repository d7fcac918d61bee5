"""Fault detection and isolation (paper §6): residual evaluation and the diagnosis of actuators and sensors."""
