"""Damaged and foreign recordings: every offline tool gives what could be read, or one line.

Needs no rclpy: the damaged files derive from a recording kept in test/data.
"""

import contextlib
import os
import signal

from conftest import examples
from hypothesis import example, given, HealthCheck, settings
from hypothesis import strategies as st
import pytest

from gear_dynamics.cli import main as cli

TOOLS = ('analyze', 'export', 'resimulate')


def _definitions_installed() -> bool:
    """Whether the standard interface definitions (.msg files) are installed here."""
    from gear_dynamics.bag.writer import DefinitionNotFound, message_definition
    try:
        message_definition('sensor_msgs/msg/JointState')
    except (DefinitionNotFound, OSError):
        return False
    return True


#: A schema whose field was renamed is told from the installed definition; without one (no
#: ROS interface packages on the machine) nothing says what the fields should be.
NEEDS_DEFINITIONS = pytest.mark.skipif(not _definitions_installed(), reason='no installed .msg '
                                       'definitions to check a damaged schema against')


#: A node recording (0.25 s, a torque step at 0.05 s, 64 KiB chunks), made once and kept: the
#: damaged files derive from fixed bytes, so the derandomized search is the same every run (a
#: recording made live differs run to run in its timing), and it stays readable as the layout
#: evolves (an old recording is the input the tools must keep reading).
NODE_RECORDING = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'data',
                              'node_recording.mcap')


with open(NODE_RECORDING, 'rb') as _f:
    GOOD = _f.read()


def test_the_kept_recording_reads_cleanly(tmp_path, capsys):
    for tool in TOOLS:
        args = [tool, NODE_RECORDING] + (['--out', str(tmp_path)] if tool == 'export' else [])
        assert cli(args) == 0, tool
        assert problems(capsys.readouterr().err) == [], tool


def problems(err):
    """The lines of stderr that report a problem (notes say what a tool chose to leave out)."""
    return [line for line in err.strip().splitlines()
            if not line.startswith('gear-dynamics: note:')]


@contextlib.contextmanager
def no_hang(seconds=30):
    def boom(*_):
        raise TimeoutError(f'hung for {seconds} s')
    old = signal.signal(signal.SIGALRM, boom)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def run_tools(path, tmp, capsys):
    """Every tool on ``path``: a partial result (0) or one error line (1), never a traceback;
    returns the exit codes."""
    capsys.readouterr()     # what an earlier, failed example left (while hypothesis shrinks)
    codes = []
    for tool in TOOLS:
        args = [tool, str(path)] + (['--out', str(tmp / 'exp')] if tool == 'export' else [])
        with no_hang():
            rc = cli(args)
        out = capsys.readouterr()
        assert 'Traceback' not in out.err
        assert rc in (0, 1)
        lines = problems(out.err)
        assert len(lines) <= 2                      # a warning and/or one error line
        if rc == 1:
            assert lines and lines[-1].startswith('gear-dynamics: error:')
        codes.append(rc)
    return codes


@settings(max_examples=examples(60), deadline=None, suppress_health_check=list(HealthCheck))
@given(cut=st.floats(0.0, 1.0), flips=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 7)),
                                               max_size=6))
# Found by the derandomized search: a flipped stamp made the order tracking divide by a zero
# mesh period; a flipped record length made the mcap reader ask for gigabytes (MemoryError).
@example(cut=0.625, flips=[(0.761833380973238, 0)])
@example(cut=0.6400440269154143, flips=[(0.761833380973238, 1)])
# Found on the kept recording by random search: a metadata value flipped to another JSON type
# (AttributeError on 'str'); a flipped field name in the JointState schema (messages without
# 'velocity'); a flipped bit inside a chunk, read without its CRC checked (stamps that did not
# advance: a zero sample spacing in the spectrum).
@example(cut=0.03125, flips=[(0.03125, 0)])
@example(cut=0.33508359004438165, flips=[(0.9031982692722791, 4)])
@example(cut=0.26641526561333256, flips=[(0.890625, 0), (0.26641526561333256, 0)])
def test_truncated_and_bit_flipped_recordings(tmp_path_factory, capsys, cut, flips):
    tmp = tmp_path_factory.mktemp('fz')
    data = bytearray(GOOD[:int(len(GOOD) * cut)])
    for pos, bit in flips:
        if data:
            data[min(int(pos * len(data)), len(data) - 1)] ^= 1 << bit
    path = tmp / 'x.mcap'
    path.write_bytes(bytes(data))
    run_tools(path, tmp, capsys)


def test_empty_and_foreign_files(tmp_path, capsys):
    (tmp_path / 'empty.mcap').write_bytes(b'')
    (tmp_path / 'text.mcap').write_text('not an mcap file at all\n' * 10)
    # An MCAP from another producer: mcap-ros2-support's own writer, a String topic.
    from mcap_ros2.writer import Writer
    with open(tmp_path / 'other.mcap', 'wb') as f:
        w = Writer(f)
        schema = w.register_msgdef('std_msgs/msg/String', 'string data\n')
        for i in range(50):
            w.write_message(topic='/chatter', schema=schema, message={'data': f'hello {i}'},
                            log_time=i * 10**7, publish_time=i * 10**7)
        w.finish()
    for name in ('empty', 'text'):
        assert run_tools(tmp_path / f'{name}.mcap', tmp_path, capsys) == [1, 1, 1], name
    assert run_tools(tmp_path / 'other.mcap', tmp_path, capsys) == [0, 0, 1]
    # The foreign file is analysed (its topic counted) but cannot be resimulated.
    assert cli(['analyze', str(tmp_path / 'other.mcap'), '--json']) == 0
    assert '"/chatter"' in capsys.readouterr().out
    assert cli(['resimulate', str(tmp_path / 'other.mcap')]) == 1
    assert 'not recorded by sim_node' in capsys.readouterr().err


@pytest.mark.parametrize('cut,codes', [(0.625, [0, 0, 0]), (0.002, [1, 1, 1])])
def test_a_cut_file_gives_what_could_be_read_or_one_error_line(tmp_path, capsys, cut, codes):
    """Both outcomes of the search, fixed: most of a file is analysed, exported and replayed
    as far as it goes (one warning); its first bytes alone are one error line per tool."""
    path = tmp_path / 'cut.mcap'
    path.write_bytes(GOOD[:int(len(GOOD) * cut)])
    assert run_tools(path, tmp_path, capsys) == codes


@pytest.mark.parametrize('old,new', [(b'uint8[] data', b'uiot8[] data'),
                                     (b'uint8 INT8', b'uint8 I!T8'),
                                     pytest.param(b'float64[] velocity', b'float64[] velocitx',
                                                  marks=NEEDS_DEFINITIONS)])
def test_a_damaged_schema_text_is_damaged_input(tmp_path, capsys, old, new):
    """Random search (no CI seed) flipped bits in a schema's text: the message-definition
    parser raised TypeError / NameError through every tool, or parsed messages without the
    type's fields (AttributeError). Now: that channel is undecodable, the tools give a partial
    result with one warning line or one error line."""
    assert old in GOOD
    path = tmp_path / 'schema.mcap'
    path.write_bytes(GOOD.replace(old, new))
    run_tools(path, tmp_path, capsys)


@pytest.mark.parametrize('old,new', [(b'"khm1": 2', b'"khm!": 2'),        # an unknown key
                                     (b'"z1": 36', b'"z1": "6'),           # JSON no more
                                     (b'"n": 0', b'"n": "')])              # in the snapshot
def test_damaged_metadata_is_damaged_input(tmp_path, capsys, old, new):
    """A damaged gear set or start state is the file's fault (exit 1, one line), not a usage
    error (exit 2); analyze still gives its result with the default gear set and a warning."""
    assert old in GOOD
    path = tmp_path / 'meta.mcap'
    path.write_bytes(GOOD.replace(old, new, 1))
    run_tools(path, tmp_path, capsys)
    assert cli(['resimulate', str(path)]) == 1
    assert 'damaged gear_dynamics metadata' in capsys.readouterr().err
    assert cli(['analyze', str(path), '--json']) == 0
    assert 'damaged' in capsys.readouterr().err
