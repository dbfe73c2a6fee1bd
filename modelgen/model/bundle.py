"""The model stage's product for one robot: the symbolic model, its simplified family and their
CasADi functions, each derived once, when first asked for."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

from modelgen.description import Robot
from modelgen.model.catalogue import model_functions, motor_space
from modelgen.model.interfaces import DynamicsModel
from modelgen.model.routes import derive_model
from modelgen.model.simplified import SimplifiedModel, fit_family
from modelgen.model.spec import FunctionSpec


@dataclass
class DerivedModel:
    robot: Robot

    @cached_property
    def model(self) -> DynamicsModel:
        """The full model in motor coordinates, by the description's derivation route (model/routes.py)."""
        return derive_model(self.robot)

    @cached_property
    def family(self) -> dict[str, SimplifiedModel]:
        """The simplified models (eq. 96 and the rigid-average family), fitted on the description's sample."""
        return fit_family(self.model)

    @cached_property
    def specs(self) -> list[FunctionSpec]:
        """Every model function as a CasADi function: what the C is printed from."""
        linear = [m for m, lin in zip(self.robot.motor_names, self.robot.linear_motors) if lin]
        return model_functions(self.model.expressions, self.family, motor_space(linear))
