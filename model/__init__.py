"""Symbolic hexacopter physics (CasADi SX): allocation, design model, truth plant."""

from hexagen.model.airframe import Airframe, AirframeError, load_airframe

__all__ = ["Airframe", "AirframeError", "load_airframe"]
