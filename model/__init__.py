"""Symbolic hexacopter physics (CasADi SX): allocation, design model, truth plant."""

from model.airframe import Airframe, AirframeError, load_airframe

__all__ = ["Airframe", "AirframeError", "load_airframe"]
