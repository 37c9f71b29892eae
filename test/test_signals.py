"""SIGINT and SIGTERM at random moments of sim_node's life: a prompt exit 0, every bag readable.

Each run starts the node as its executable does (``gear_dynamics.ros.run``), waits for a moment
of its life (importing, constructing, running, recording, splitting files, switching recording
with ~/set_recording, changing parameters), sends the signal after a random delay and measures
how long the node takes to exit. Every process is killed in a ``finally``.
"""

import glob
import os
import random
import signal
import subprocess
import sys
import threading
import time

from domains import domain  # noqa: E402
import pytest

rclpy = pytest.importorskip('rclpy')

from gear_dynamics import bag  # noqa: E402

pytestmark = pytest.mark.ros
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MOMENTS = ('start', 'running', 'recording', 'split', 'toggle', 'params')
# A prompt exit, not a hang: the spin loop wakes every 50 ms and the recording is finished at
# once (typically well under a second, README). The bound leaves room for a machine loaded by a
# second test run beside this one; it would still catch a wait for a timeout or a stuck join.
EXIT_WITHIN = 10.0


class Node:
    """A sim_node process with its stderr collected line by line."""

    def __init__(self, tmp, dom, moment):
        args = ['-p', f'record.path:={tmp}']
        if moment in ('recording', 'split', 'params'):
            args += ['-p', 'record.enabled:=true']
        if moment == 'split':
            args += ['-p', 'record.split_size:=60000', '-p', 'record.chunk_size:=16384']
        env = dict(os.environ, PYTHONPATH=ROOT, ROS_DOMAIN_ID=str(dom))
        self.proc = subprocess.Popen([sys.executable, '-m', 'gear_dynamics.ros.run', '--ros-args',
                                      *args], env=env, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, text=True)
        self.lines = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stderr:
            self.lines.append(line)

    def wait_for(self, text, timeout=30.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if any(text in line for line in self.lines):
                return
            assert self.proc.poll() is None, ''.join(self.lines)
            time.sleep(0.01)
        raise TimeoutError(f'no {text!r} in: {"".join(self.lines)}')

    def wait_until_catching(self, sig, timeout=10.0):
        """Wait until the process has a handler for ``sig`` (SigCgt in /proc/<pid>/status)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with open(f'/proc/{self.proc.pid}/status') as f:
                caught = next(int(line.split()[1], 16) for line in f
                              if line.startswith('SigCgt:'))
            if caught & (1 << (sig - 1)):
                return
            time.sleep(0.001)
        raise TimeoutError(f'{sig!r} never caught: {"".join(self.lines)}')

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)


class Probe:
    """Service clients in their own context, to toggle recording and set parameters."""

    def __init__(self, dom):
        from rcl_interfaces.srv import SetParameters
        from rclpy.executors import SingleThreadedExecutor
        from std_srvs.srv import SetBool
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=dom)
        self.node = rclpy.create_node('signal_probe', context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.record = self.node.create_client(SetBool, '/sim_node/set_recording')
        self.params = self.node.create_client(SetParameters, '/sim_node/set_parameters')

    def ready(self, timeout=20.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.record.service_is_ready() and self.params.service_is_ready():
                return True
            self.ex.spin_once(timeout_sec=0.05)
        return False

    def churn(self, kind, seconds, rng):
        """Fire requests without waiting for their answers for ``seconds``."""
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters
        from std_srvs.srv import SetBool
        end = time.monotonic() + seconds
        on = True
        while time.monotonic() < end:
            if kind == 'toggle':
                on = not on
                self.record.call_async(SetBool.Request(data=on))
            else:
                value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                       double_value=rng.uniform(1.5e8, 3e8))
                self.params.call_async(SetParameters.Request(parameters=[
                    Parameter(name=rng.choice(['gear.khm1', 'gear.khm2']), value=value)]))
            self.ex.spin_once(timeout_sec=rng.uniform(0.0, 0.05))

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def one_life(tmp, dom, moment, sig, rng):
    node = Node(tmp, dom, moment)
    probe = None
    try:
        if moment == 'start':
            # From the instant the process catches SIGTERM (before that no program can: the
            # interpreter is still starting), through the imports, rclpy.init, the kernels and
            # the node's construction.
            node.wait_until_catching(signal.SIGTERM)
            time.sleep(rng.uniform(0.0, 1.2))
        else:
            node.wait_for('publishing at')
            if moment == 'running':
                time.sleep(rng.uniform(0.0, 0.5))
            elif moment == 'recording':
                node.wait_for('recording to')
                time.sleep(rng.uniform(0.0, 0.2))
            elif moment == 'split':
                end = time.monotonic() + 20
                while len(glob.glob(str(tmp / '*' / '*.mcap'))) < 2 and time.monotonic() < end:
                    time.sleep(0.01)
                time.sleep(rng.uniform(0.0, 0.3))   # files split every few tens of ms here
            else:
                probe = Probe(dom)
                assert probe.ready(), ''.join(node.lines)
                probe.churn(moment, rng.uniform(0.05, 0.6), rng)
        sent = time.monotonic()
        node.proc.send_signal(sig)
        rc = node.proc.wait(timeout=30)
        took = time.monotonic() - sent
        node._reader.join(timeout=5)
        err = ''.join(node.lines)
        assert rc == 0, (moment, sig, rc, err)
        assert took < EXIT_WITHIN, (moment, sig, took, err)
        assert 'Traceback' not in err, err
        for path in glob.glob(str(tmp / '*')):
            rec = bag.read(path)
            assert rec.summary and not rec.damage, (moment, path, rec.damage)
        return took
    finally:
        node.kill()
        if probe is not None:
            probe.close()


#: Lives run side by side: a node's start waits on I/O and on its random delays, so two at a
#: once halve the wall time of the hundred (each in its own ROS domain) and load the machine as
#: a busy rig PC would, which the exit bound allows for.
CONCURRENT_LIVES = 2


def lives(n, seed, tmp_path_factory):
    from concurrent.futures import ThreadPoolExecutor

    tmps = [tmp_path_factory.mktemp(f'life{i}') for i in range(n)]   # not from the threads

    def life(i):
        moment = MOMENTS[i % len(MOMENTS)]
        sig = (signal.SIGINT, signal.SIGTERM)[(i // len(MOMENTS)) % 2]
        tmp = tmps[i]
        # Each life its own draws: the same delays whatever the order the threads run in.
        return moment, one_life(tmp, domain(12 + i % 8), moment, sig,
                                random.Random(seed * 100_003 + i))

    times = {}
    with ThreadPoolExecutor(CONCURRENT_LIVES) as pool:
        for moment, took in pool.map(life, range(n)):
            times.setdefault(moment, []).append(took)
    print('\nexit after the signal, s (max per moment): ' + ', '.join(
        f'{m} {max(t):.2f}' for m, t in times.items()))


def test_signals_at_a_dozen_moments_end_the_node_cleanly(tmp_path_factory):
    lives(12, 1, tmp_path_factory)


@pytest.mark.slow
def test_signals_at_a_hundred_random_moments_end_the_node_cleanly(tmp_path_factory):
    lives(102, 2, tmp_path_factory)


def test_a_signal_inside_native_callbacks_is_acted_on_when_they_return():
    """A signal inside native code with Python callbacks is deferred to the call's end.

    Found by the signal test: SIGTERM inside numba's LLVM ctypes callback (kernel loading) was
    printed and dropped by ctypes.
    """
    import os
    import signal as sig

    from gear_dynamics.ros.signals import ShutdownRequest, SignalGate
    gate = SignalGate()
    try:
        gate.arm()
        reached = []
        with pytest.raises(ShutdownRequest):
            with gate.deferred():
                os.kill(os.getpid(), sig.SIGTERM)     # recorded, not raised, in here
                reached.append('end of the native call')
        assert reached and gate.requested
        gate.hold()
        with gate.deferred():                         # a gate that only records stays quiet
            os.kill(os.getpid(), sig.SIGINT)
        assert gate.signum == sig.SIGINT
    finally:
        gate.restore()


CHECK_NOTHING_COMPILED_BEFORE = """
import sys
import rclpy
from numba.core.dispatcher import Dispatcher
import gear_dynamics.model.kernels as K
from gear_dynamics.model.engine import compile_kernels
from gear_dynamics.ros.sim_node import SimNode

def compiled():
    return sorted(n for n, f in vars(K).items() if isinstance(f, Dispatcher) and f.signatures)

def load_kernels():
    early = compiled()
    print('compiled before the deferred load:', early)
    return compile_kernels()

rclpy.init()
node = SimNode(load_kernels=load_kernels)
print('after:', len(compiled()) > 0)
node.destroy_node()
rclpy.try_shutdown()
"""


def test_no_kernel_compiles_outside_the_deferred_load():
    """Every numba compilation (or cache load) of the node's start runs inside ``load_kernels``,
    which main() wraps in the signal gate's deferral: a signal inside llvmlite's native calls
    would otherwise leave half-made objects (a traceback at exit, found by a loaded run)."""
    if os.environ.get('GEAR_DYNAMICS_NO_JIT'):
        pytest.skip('no JIT: nothing compiles')
    env = dict(os.environ, PYTHONPATH=ROOT, ROS_DOMAIN_ID=str(domain(25)))
    r = subprocess.run([sys.executable, '-c', CHECK_NOTHING_COMPILED_BEFORE], env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert 'compiled before the deferred load: []' in r.stdout, r.stdout
    assert 'after: True' in r.stdout, r.stdout
