"""Controllers: the registry of the thesis's laws and their CasADi step functions."""

from modelgen.control.laws import (
    Controller,
    FeedforwardModel,
    LawContext,
    LawOutput,
    ZoneCoordinates,
    build_controller,
    build_controllers,
    check_gains,
    feedforward,
    regressor_full,
    regressor_simplified,
    zone_coordinates,
)
from modelgen.control.registry import ControllerSpec, Parameter, State, TuningRule, help_text, registry, run_label, spec

__all__ = [
    "Controller",
    "ControllerSpec",
    "FeedforwardModel",
    "LawContext",
    "LawOutput",
    "Parameter",
    "State",
    "TuningRule",
    "ZoneCoordinates",
    "build_controller",
    "build_controllers",
    "check_gains",
    "feedforward",
    "help_text",
    "regressor_full",
    "regressor_simplified",
    "registry",
    "run_label",
    "spec",
    "zone_coordinates",
]
