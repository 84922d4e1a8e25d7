"""NodeConfig and ParameterValues: a node's configuration read from its parameter values, errors named."""

from __future__ import annotations

from dataclasses import FrozenInstanceError, dataclass

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from crs_common.ros.node import NodeConfig, ParameterValues
from crs_common.validation import CrsValueError


class DemoError(CrsValueError):
    """The package error the demo configuration's error derives from."""


@dataclass(frozen=True)
class DemoConfig(NodeConfig, error_base=DemoError):
    rate: float
    steps: int
    T_a_b: np.ndarray

    @classmethod
    def read(cls, p: ParameterValues) -> DemoConfig:
        return cls(p.positive("rate"), p.integer("steps", 1), p.pose("pose"))


GOOD = {"rate": 10.0, "steps": 3, "pose": [0.1, 0.2, 0.3, 0.4, -0.5, 0.6]}


def test_a_config_is_read_from_the_values() -> None:
    config = DemoConfig.from_parameters(GOOD)
    assert (config.rate, config.steps) == (10.0, 3)
    R = Rotation.from_euler("ZYX", GOOD["pose"][3:]).as_matrix()  # the pose convention, by scipy
    np.testing.assert_allclose(config.T_a_b[:3, :3], R, atol=1e-15)
    np.testing.assert_array_equal(config.T_a_b[:3, 3], GOOD["pose"][:3])
    with pytest.raises(FrozenInstanceError):
        config.rate = 1.0  # type: ignore[misc]


def test_each_config_class_has_its_own_named_error() -> None:
    assert DemoConfig.error.__name__ == "DemoConfigError" and issubclass(DemoConfig.error, DemoError)

    @dataclass(frozen=True)
    class Other(NodeConfig):
        @classmethod
        def read(cls, p: ParameterValues) -> Other:
            return cls()

    assert Other.error is not DemoConfig.error and issubclass(Other.error, CrsValueError)
    assert not issubclass(Other.error, DemoError)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"rate": 0.0}, "rate: expected a value > 0, got 0.0"),
        ({"steps": 0}, "steps: expected an integer >= 1, got 0"),
        ({"pose": [0.0] * 5}, r"pose \[x y z phi alpha psi\] \(m, rad\): expected shape \(6,\), got \(5,\)"),
        ({"pose": [0.0] * 5 + [float("nan")]}, "pose .*: expected finite values"),
    ],
)
def test_a_bad_value_raises_the_config_error_naming_the_parameter(change: dict, message: str) -> None:
    with pytest.raises(DemoConfig.error, match=message):
        DemoConfig.from_parameters({**GOOD, **change})


def test_parameter_values_is_a_read_only_view_of_the_values() -> None:
    values = ParameterValues(GOOD, DemoError)
    assert dict(values) == GOOD and len(values) == 3 and values["steps"] == 3
    with pytest.raises(DemoError, match=r"pose \(m\): expected shape \(3,\), got \(6,\)"):
        values.array("pose", (3,), "m")
