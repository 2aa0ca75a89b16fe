"""Every parameter, topic and doc page the code declares is documented where users look."""

import re

import pytest

from conftest import REPO
from tcp_muscle_control.params.controller import CONTROLLER_PARAMS
from tcp_muscle_control.params.dac import DAC_PARAMS, FINGER_DAC_PARAMS
from tcp_muscle_control.params.load_cell import CELL_PARAMS, LOAD_CELL_PARAMS
from tcp_muscle_control.params.muscle_sim import MODEL_PARAMS, MUSCLE_SIM_PARAMS
from tcp_muscle_control.params.pwm import FINGER_PWM_PARAMS, PWM_PARAMS


pytestmark = pytest.mark.unit

PAGES = [
    ('doc/force_controller.md', CONTROLLER_PARAMS),
    ('doc/dac_driver.md', DAC_PARAMS + FINGER_DAC_PARAMS),
    ('doc/pwm_driver.md', PWM_PARAMS + FINGER_PWM_PARAMS),
    ('doc/load_cell_driver.md', LOAD_CELL_PARAMS + CELL_PARAMS),
    ('doc/simulation.md', MUSCLE_SIM_PARAMS + MODEL_PARAMS),
]


@pytest.mark.parametrize('page, specs', PAGES, ids=[p for p, _ in PAGES])
def test_every_parameter_is_documented(page, specs):
    text = (REPO / page).read_text()
    missing = [s.name for s in specs if s.name not in text]
    assert not missing, f'{page} does not document {missing}'


def test_readme_links_resolve_and_name_the_public_topics():
    readme = (REPO / 'README.md').read_text()
    for link in re.findall(r'\]\(((?:doc/)[^)#]+)\)', readme):
        assert (REPO / link).is_file(), link
    for page in (REPO / 'doc').glob('*.md'):
        assert f'doc/{page.name}' in readme, f'README does not link {page.name}'
    for topic in ('<ns>/<finger>/force_setpoint', '<ns>/force_setpoints', '<ns>/<finger>/force',
                  '<ns>/<finger>/voltage_squared', '<ns>/<finger>/applied_voltage_squared',
                  '<ns>/estop', '/diagnostics', 'make demo', 'make test', '`/hand` by default',
                  'PushRosNamespace', 'frame_prefix'):
        assert topic in readme, topic


def test_readme_stays_short():
    # Detail belongs in doc/, behind one link each; the README is the way in.
    lines = (REPO / 'README.md').read_text().count('\n')
    assert lines <= 250, f'README.md has {lines} lines; move detail into doc/'
