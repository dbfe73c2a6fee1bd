"""The model stage's product for one robot: the symbolic model, its simplified family and their
CasADi functions, each derived once, when first asked for."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

from modelgen.description import Robot
from modelgen.model.dynamics import Model, derive
from modelgen.model.functions import FunctionSpec, build_model_functions
from modelgen.model.simplified import SimplifiedModel, fit_family


@dataclass
class DerivedModel:
    robot: Robot

    @cached_property
    def model(self) -> Model:
        """The full symbolic model in motor coordinates (Euler-Lagrange through the transmissions)."""
        return derive(self.robot)

    @cached_property
    def family(self) -> dict[str, SimplifiedModel]:
        """The simplified models (eq. 96 and the rigid-average family), fitted on the description's sample."""
        return fit_family(self.model)

    @cached_property
    def specs(self) -> list[FunctionSpec]:
        """Every model function as a CasADi function: what the C is printed from."""
        return build_model_functions(self.model, self.family)
