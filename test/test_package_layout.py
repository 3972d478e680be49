"""The package is a normal ament_python package and keeps ROS out of its core."""

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ROS_IMPORT = re.compile(r'^\s*(import|from)\s+(rclpy|[a-z_]+_msgs|std_srvs)\b', re.MULTILINE)


def test_only_ros_and_nodes_import_rclpy_or_messages():
    offenders = []
    for path in (ROOT / 'gnfactor_ros').rglob('*.py'):
        relative = path.relative_to(ROOT / 'gnfactor_ros')
        if relative.parts[0] in ('ros', 'nodes'):
            continue
        if ROS_IMPORT.search(path.read_text()):
            offenders.append(str(relative))
    assert offenders == []


def test_package_xml_is_format_3_with_ament_python():
    root = ET.parse(ROOT / 'package.xml').getroot()
    assert root.get('format') == '3'
    assert root.findtext('name') == 'gnfactor_ros'
    assert root.find('export/build_type').text == 'ament_python'
    assert 'rclpy' in {e.text for e in root.findall('exec_depend')}
    assert (ROOT / 'resource' / 'gnfactor_ros').is_file()


def test_every_console_script_resolves_to_a_callable():
    import importlib
    text = (ROOT / 'setup.py').read_text()
    scripts = re.findall(r"'([\w-]+) = ([\w.]+):(\w+)'", text)
    assert scripts, 'setup.py declares no console_scripts'
    for name, module, func in scripts:
        assert callable(getattr(importlib.import_module(module), func)), name


@pytest.mark.parametrize('folder', ['config', 'msgs_doc', 'test', 'bags'])
def test_top_level_folders_exist(folder):
    assert (ROOT / folder).is_dir()


def test_ci_runs_exactly_the_readme_test_command():
    readme_lines = (ROOT / 'README.md').read_text().splitlines()[:8]
    test_command = next(line.split('#')[0].strip() for line in readme_lines
                        if 'pytest' in line)
    ci = (ROOT / '.ci' / 'run').read_text()
    assert test_command in ci
