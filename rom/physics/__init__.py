"""Closed-form physics: packed beds, drag, orifice discharge, gas properties, kinematic descent."""
