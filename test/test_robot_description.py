"""The xArm7 description comes from the example-robot-data wheel, meshes included."""

import re

import pytest

from gnfactor_ros.robot_description import resolve_package_uri, xarm7_urdf_path


def test_the_urdf_is_found_and_names_the_seven_joints():
    text = xarm7_urdf_path().read_text()
    for i in range(1, 8):
        assert f'<joint name="joint{i}" type="revolute">' in text


def test_every_mesh_uri_resolves_to_a_file():
    uris = re.findall(r'filename="([^"]+)"', xarm7_urdf_path().read_text())
    assert uris
    for uri in uris:
        assert resolve_package_uri(uri).is_file(), uri


def test_a_foreign_uri_is_named():
    with pytest.raises(ValueError, match="'package://other/x.stl'"):
        resolve_package_uri('package://other/x.stl')
