"""PyBullet connections and URDF loading, with pybullet's C chatter kept quiet; pybullet's
errors turned into the callers' own (:func:`errors_as`).

The kinematics layer (``twin.ik``, ``twin.selfmask``: IK and the robot's own pixels, on a DIRECT
client of their own) and the simulation (``twin.sim``, ``twin.datagen``) connect through here;
nothing above them sees ``pybullet.error``.

``pybullet_utils.bullet_client.BulletClient`` prints ``argv[0]=`` from C on every DIRECT
connection (bullet3 issue #4514); the data generator and the IK solver open many, so
:func:`connect` opens one with that line kept out of the process's standard output.

``loadURDF`` prints ``b3Warning`` blocks from C straight to file descriptor 1, such as "No
inertial data for link, using mass=1, localinertiadiagonal = 1,1,1, ..." for every link without
an ``<inertial>`` (Baxter's ``base`` link has none, and the world and each arm's IK solver load
Baxter). :func:`load_urdf` loads with that output captured, and puts it into the exception when
the load fails; clients made by :func:`connect` load every URDF that way.
"""
from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import re
import sys
import tempfile
from dataclasses import dataclass

import pybullet as pb
from pybullet_utils.bullet_client import BulletClient

__all__ = ["Captured", "QuietClient", "connect", "errors_as", "load_urdf", "quiet"]


_LIBC = None


def _flush_all() -> None:
    """Flush Python's and the C library's buffered standard streams."""
    global _LIBC
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, OSError, ValueError):
            pass
    # pybullet prints with C stdio, which buffers whole blocks when fd 1 is a pipe or a file: a
    # warning printed inside quiet() would otherwise wait in the buffer and come out after the
    # descriptors are put back.
    try:
        if _LIBC is None:
            _LIBC = ctypes.CDLL(None)
        _LIBC.fflush(None)
    except (OSError, AttributeError):
        pass  # no C library to reach (not a POSIX system): Python's own flush is all there is


@dataclass
class Captured:
    """What was written to file descriptors 1 and 2 inside :func:`quiet`.

    Attributes:
        text: the output, decoded as UTF-8 (bad bytes replaced); set when the ``with`` block
            ends, also when it ends by an exception, and "" until then.
    """

    text: str = ""


@contextlib.contextmanager
def quiet():
    """Capture file descriptors 1 and 2 at the OS level for the duration of the block.

    Whatever is written to standard output or error inside the block, by Python or by C code
    such as pybullet's ``b3Printf``/``b3Warning``, goes to a temporary file instead. Yields a
    :class:`Captured` whose ``text`` holds it once the block has ended. The descriptors are
    put back even when the block raises. Other threads' output during the block is captured
    too, so keep the block short. Where a descriptor cannot be duplicated (closed, as under
    ``pythonw``), nothing is redirected.
    """
    captured = Captured()
    saved: list[int] = []
    try:
        for fd in (1, 2):
            saved.append(os.dup(fd))
    except OSError:
        for s in saved:
            os.close(s)
        yield captured
        return
    with tempfile.TemporaryFile() as sink:
        _flush_all()  # what was printed before the block still goes to the real streams
        try:
            for fd in (1, 2):
                os.dup2(sink.fileno(), fd)
            yield captured
        finally:
            _flush_all()
            for fd, s in zip((1, 2), saved):
                os.dup2(s, fd)
                os.close(s)
            sink.seek(0)
            captured.text = sink.read().decode("utf-8", errors="replace")


# The "b3Warning[file,line]:" / "b3Error[file,line]:" line that starts each bullet3 message.
_B3_HEADER = re.compile(r"b3(Warning|Error)\[[^\]]*\]:\s*")


def _b3_messages(text: str) -> list[tuple[str, str]]:
    """Split captured bullet3 output into (kind, message) pairs; kind is "Warning", "Error" or
    "" for text before the first header (plain ``b3Printf`` notes)."""
    parts = _B3_HEADER.split(text)
    out = [("", parts[0].strip())]
    out += [(parts[i], parts[i + 1].strip()) for i in range(1, len(parts) - 1, 2)]
    return [(k, m) for k, m in out if m]


def _load_quietly(load, file_name, *args, **kwargs) -> int:
    """``load(str(file_name), *args, **kwargs)`` inside :func:`quiet`; see :func:`load_urdf`."""
    failure = None
    with quiet() as out:
        try:
            body = load(str(file_name), *args, **kwargs)
        except pb.error as exc:
            failure = exc
    messages = _b3_messages(out.text)
    if failure is not None:
        # pybullet's own message is only "Cannot load URDF file."; the reason (file not found,
        # XML error, missing mesh) is in what it printed.
        said = "; ".join(m for _, m in messages) or "no reason captured"
        raise pb.error(f"{str(failure).rstrip('.')} {str(file_name)!r}: {said}") from failure
    # A load that succeeds may still report a real problem; only warnings and notes are noise.
    errors = [m for k, m in messages if k == "Error"]
    if errors:
        print(f"pybullet, loading {str(file_name)!r}: " + "; ".join(errors), file=sys.stderr,
              flush=True)
    return body


def load_urdf(client, file_name, *args, **kwargs) -> int:
    """``client.loadURDF(file_name, *args, **kwargs)`` without pybullet's warnings on the output.

    Clients made by :func:`connect` already load this way; this is for other clients.

    Args:
        client: a ``BulletClient`` (or the ``pybullet`` module itself).
        file_name: the URDF (str or path), as for ``loadURDF``: absolute, or found on the
            client's search path.
        *args, **kwargs: the rest of ``loadURDF``'s arguments (base position and orientation,
            ``useFixedBase``, ``flags``, ``globalScaling``, ...).

    Returns:
        The new body's unique id.

    Raises:
        pybullet.error: when pybullet cannot load the file, with what pybullet printed about
            it in the message, e.g. ``Cannot load URDF file 'x.urdf': URDF file 'x.urdf' not
            found``. Warnings and notes of a load that succeeds are dropped; ``b3Error``
            messages of one that succeeds go to standard error.
    """
    if isinstance(client, QuietClient):
        return client.loadURDF(file_name, *args, **kwargs)
    return _load_quietly(client.loadURDF, file_name, *args, **kwargs)


class QuietClient(BulletClient):
    """A ``BulletClient`` whose ``loadURDF`` keeps pybullet's warnings off the output.

    It behaves as :func:`load_urdf` does; every other call goes to pybullet unchanged.  Each
    pybullet function, bound to this client, is looked up once and kept (``BulletClient`` builds
    it anew on every call, a tenth of the twin's per-step Python work); ``disconnect`` drops them.
    """

    def __getattr__(self, name):
        attribute = super().__getattr__(name)
        if isinstance(attribute, functools.partial):
            self.__dict__[name] = attribute         # found without ``__getattr__`` from now on
        return attribute

    def disconnect(self, *args, **kwargs):
        """pybullet's ``disconnect`` of this client; the functions bound to it are dropped."""
        for name in [k for k, v in self.__dict__.items() if isinstance(v, functools.partial)]:
            del self.__dict__[name]
        client, self._client = self._client, -1
        return pb.disconnect(*args, physicsClientId=client, **kwargs)

    def loadURDF(self, fileName, *args, **kwargs) -> int:
        """pybullet's ``loadURDF`` on this client, quietly; see :func:`load_urdf`."""
        raw = functools.partial(pb.loadURDF, physicsClientId=self._client)
        return _load_quietly(raw, fileName, *args, **kwargs)


def connect(gui: bool = False) -> QuietClient:
    """A new PyBullet client: headless DIRECT by default, the GUI when ``gui`` is true.

    Its ``loadURDF`` is quiet (see :func:`load_urdf`), so the world, the IK solver and the
    object loaders keep pybullet's per-link warnings off the output without doing anything.
    """
    if gui:
        return QuietClient(connection_mode=pb.GUI)
    with quiet() as out:
        client = QuietClient(connection_mode=pb.DIRECT)
    if client._client < 0:  # not connected: pybullet's reason is worth seeing, not "argv[0]="
        sys.stderr.write(out.text)
    return client


def errors_as(error: type[Exception]):
    """A decorator: ``pybullet.error`` raised inside the function comes out as ``error`` (chained
    to it, with pybullet's message), so that the layers above need not import pybullet to
    catch it.  Other exceptions pass unchanged.

    Args:
        error: the exception class raised instead, built from one message string (e.g.
            ``twin.drivers.base.DriverError``).
    """
    def decorate(fn):
        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            try:
                return fn(*args, **kwargs)
            except pb.error as exc:
                raise error(f"pybullet: {exc}") from exc

        return wrapper

    return decorate
