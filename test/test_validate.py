"""One vector check (core.validate.vector) for node parameters, scenario fields and gains:
the same one line, each prefixed with where the field is."""

import math

import numpy as np
import pytest


def test_vector_names_the_field_and_the_value():
    from clhbvs_ros.core import validate
    assert validate.vector([1, 2.5], "a", 2).tolist() == [1.0, 2.5]
    for args, message in (
            (([1.0, 2.0], "K_d", 7), "K_d = [1.0, 2.0]: expected 7 numbers"),
            (("abc", "x", 3), "x = 'abc': expected 3 numbers"),
            (([[1, 2, 3]], "x", 3), "x = [[1, 2, 3]]: expected 3 numbers"),
            (([1.0, math.nan], "x", 2), "x = [1.0, nan]: x[1] = nan is not finite"),
            (([1.0, 0.0], "K_d", 2, 0.0, 1000.0, True),
             "K_d = [1.0, 0.0]: K_d[1] = 0.0 is outside (0, 1000]"),
            (([2.0], "t", 1, -1.0, 1.0), "t = [2.0]: t[0] = 2.0 is outside [-1, 1]")):
        with pytest.raises(ValueError) as exc:
            validate.vector(*args)
        assert str(exc.value) == message


def test_parameters_scenario_fields_and_gains_say_the_same():
    from clhbvs_ros.core.cl_hbvs import Gains
    from clhbvs_ros.core.scenario import _vector, ScenarioError
    from clhbvs_ros.nodes.params import ConfigError, vector_parameter
    bad = [1.0, -2.0, 3.0]
    with pytest.raises(ConfigError, match=r"^parameter K_p = \[1.0, -2.0, 3.0\]: "
                                          r"K_p\[1\] = -2.0 is outside \(0, 10000\]$"):
        vector_parameter({"K_p": bad}, "K_p", 3, 0.0, 1e4, open_lo=True)
    with pytest.raises(ScenarioError, match=r"^field 'controller.K_p' = \[1.0, -2.0, 3.0\]: "
                                            r"'controller.K_p'\[1\] = -2.0 is outside "
                                            r"\(0, inf\]$"):
        _vector({"controller": {"K_p": bad}}, "controller.K_p", 3, positive=True)
    with pytest.raises(ValueError, match=r"^gain K_p = \[1.0, -2.0, 3.0\]: K_p\[1\] = -2.0 "
                                         r"is outside \(0, inf\]$"):
        Gains(K_p=np.array(bad))
    with pytest.raises(ValueError, match=r"^gain K_omega = \[1.0, 2.0\]: expected 3 numbers$"):
        Gains(K_omega=[1.0, 2.0])


def test_hand_eye_rotation_parameter_is_checked_in_the_core():
    from clhbvs_ros.nodes.arm_parameters import hand_eye_rotation, PAPER_FLANGE_R_CAMERA
    from clhbvs_ros.nodes.params import ConfigError
    R = hand_eye_rotation({"flange_T_camera.R": PAPER_FLANGE_R_CAMERA})
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.linalg.det(R) > 0
    with pytest.raises(ConfigError, match=r"flange_T_camera.R\[0\] = 2.0 is outside \[-1, 1\]"):
        hand_eye_rotation({"flange_T_camera.R": [2.0] + [0.0] * 8})
    with pytest.raises(ConfigError, match="expected 9 numbers"):
        hand_eye_rotation({"flange_T_camera.R": [1.0] * 3})
    with pytest.raises(ConfigError, match="is not a rotation matrix"):
        hand_eye_rotation({"flange_T_camera.R": [1.0, 0, 0, 0, 1, 0, 0, 0, -1]})
