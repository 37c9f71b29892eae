"""What a newcomer reads first: the licence, the citation, the picture, the defaults."""

import os
import re

from gear_dynamics.cli import build_parser

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _read(name):
    with open(os.path.join(ROOT, name)) as f:
        return f.read()


def test_the_licence_file_is_the_one_package_xml_and_setup_py_name():
    assert 'Apache License' in _read('LICENSE') and 'Version 2.0' in _read('LICENSE')
    assert '<license>Apache-2.0</license>' in _read('package.xml')
    assert "license='Apache-2.0'" in _read('setup.py')


def test_the_readme_cites_the_paper_and_shows_a_figure_that_exists():
    readme = _read('README.md')
    assert 'doi:10.1155/2010/124148' in readme
    assert 'Influence of Asymmetric Mesh Stiffness' in readme
    images = re.findall(r'!\[[^\]]*\]\(([^)]+)\)', readme)
    assert images and all(os.path.exists(os.path.join(ROOT, p)) for p in images)
    assert not re.search(r'\b[A-Z_]+_FIGURES\b', readme)          # no figure left unfilled


def test_figures_are_written_to_the_working_directory_not_over_the_tracked_ones():
    parser = build_parser()
    assert parser.parse_args(['reproduce']).out == 'figures'
    assert parser.parse_args(['paper-fit']).out == 'figures'
