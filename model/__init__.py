"""Symbolic hexacopter physics (CasADi SX): allocation, design model, truth plant."""

from model.airframe import AirframeError, Airframe, load_airframe

__all__ = ["AirframeError", "Airframe", "load_airframe"]
