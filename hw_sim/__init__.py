"""Simulated hardware for the ZodiAq firmware: I2C bus, chips, modem, physics, scenarios.

Device and physics models here are independent implementations of the datasheets and of
docs/model.md; they never import zodiaq_fw, so one bug is not mirrored on both sides.
"""
