"""twin.bullet: DIRECT clients and URDF loads without pybullet's C chatter on the output."""
import os
import subprocess
import sys
import textwrap

import pybullet as pb
import pytest

from twin.bullet import connect, load_urdf, quiet

RAW = ("from pybullet_utils.bullet_client import BulletClient; import pybullet as pb; "
       "BulletClient(pb.DIRECT).disconnect(); print('done')")
QUIET = ("from twin.bullet import connect; c = connect(); c.stepSimulation(); "
         "print('bodies', c.getNumBodies()); c.disconnect(); print('done')")

# One link with a collision box and no <inertial>: pybullet warns "No inertial data for link".
BARE_URDF = """<?xml version="1.0"?>
<robot name="bare">
  <link name="bare_link">
    <collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision>
  </link>
</robot>
"""
WARNING = "No inertial data"


def _run(code: str) -> subprocess.CompletedProcess:
    # Without PYTHONUNBUFFERED (which also makes C stdio unbuffered), pipes make C stdio buffer
    # its output: the case where a warning printed while redirected could come out later.
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                          text=True, check=True, env=env)


def test_connect_keeps_stdout_clean_and_restores_it():
    if "argv[0]=" not in _run(RAW).stdout:
        pytest.skip("this pybullet build does not print argv[0]= on DIRECT connections")
    out = _run(QUIET).stdout
    assert "argv[0]=" not in out
    assert out.splitlines() == ["bodies 0", "done"]  # prints after connect() still reach stdout


@pytest.fixture
def bare_urdf(tmp_path):
    path = tmp_path / "bare.urdf"
    path.write_text(BARE_URDF)
    return path


def test_loading_a_link_without_inertia_is_quiet_and_a_missing_file_raises(bare_urdf, tmp_path):
    raw = _run(f"""
        import pybullet as pb
        pb.connect(pb.DIRECT)
        pb.loadURDF({str(bare_urdf)!r})
    """)
    if WARNING not in raw.stdout + raw.stderr:
        pytest.skip("this pybullet build does not warn about links without inertial data")
    missing = tmp_path / "missing.urdf"
    done = _run(f"""
        import pybullet as pb
        from twin.bullet import connect, load_urdf
        print("before", flush=True)
        c = connect()
        print("body", c.loadURDF({str(bare_urdf)!r}, [0, 0, 1], useFixedBase=True))
        other = pb.connect(pb.DIRECT)
        print("raw", load_urdf(pb, {str(bare_urdf)!r}, physicsClientId=other))
        for load in (c.loadURDF, lambda f: load_urdf(pb, f, physicsClientId=other)):
            try:
                load({str(missing)!r})
            except pb.error as exc:
                print("raised:", exc)
        print("after")
    """)
    assert WARNING not in done.stdout and WARNING not in done.stderr
    assert "b3Warning" not in done.stdout and "b3Warning" not in done.stderr
    lines = done.stdout.splitlines()
    assert lines[:3] == ["before", "body 0", "raw 0"] and lines[-1] == "after"
    # Both failures raise pybullet.error and say why (pybullet printed it, it says only
    # "Cannot load URDF file." itself).
    reason = f"raised: Cannot load URDF file {str(missing)!r}: URDF file '{missing}' not found"
    assert lines[3:5] == [reason, reason]


def test_malformed_urdf_raises_with_the_parser_message(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text('<?xml version="1.0"?>\n<robot name="bad"><link name="a"></robot>\n')
    c = connect()
    try:
        with pytest.raises(pb.error, match="Cannot load URDF file.*bad.urdf"):
            c.loadURDF(str(bad))
    finally:
        c.disconnect()


class _FakeClient:
    """Writes as pybullet's C code does, to the descriptors, then succeeds."""

    def loadURDF(self, name, *args, **kwargs):
        os.write(1, b"b3Warning[BulletUrdfImporter.cpp,126]:\nsome noise")
        os.write(1, b"b3Error[BulletUrdfImporter.cpp,121]:\nreal trouble")
        return 7


def test_load_urdf_drops_warnings_but_passes_errors_on(capfd):
    assert load_urdf(_FakeClient(), "thing.urdf") == 7
    out, err = capfd.readouterr()
    assert out == ""
    assert "some noise" not in err and "real trouble" in err and "thing.urdf" in err


def test_quiet_captures_c_output_and_restores_the_descriptors_after_an_error():
    code = """
        import ctypes, os
        from twin.bullet import quiet
        print("before", flush=True)
        try:
            with quiet() as got:
                ctypes.CDLL(None).printf(b"from C stdio\\n")  # buffered by C stdio
                os.write(2, b"to fd 2\\n")
                print("from Python")
                raise RuntimeError("boom")
        except RuntimeError:
            pass
        print("after")
        print(sorted(got.text.splitlines()))
    """
    done = _run(code)
    assert done.stdout.splitlines() == [
        "before", "after", str(sorted(["from C stdio", "to fd 2", "from Python"]))]
    assert "to fd 2" not in done.stderr


def test_quiet_in_process_under_fd_capture(capfd):
    print("kept", flush=True)
    with quiet() as got:
        os.write(1, b"dropped\n")
    os.write(2, b"also kept\n")
    out, err = capfd.readouterr()
    assert got.text == "dropped\n" and out == "kept\n" and err == "also kept\n"


def test_a_client_keeps_its_bound_functions_until_it_disconnects():
    a, b = connect(), connect()
    try:
        a.createMultiBody(baseMass=1.0)
        assert "createMultiBody" in vars(a) and "createMultiBody" not in vars(b)
        assert (a.getNumBodies(), b.getNumBodies()) == (1, 0)      # each bound to its own client
        a.disconnect()
        assert a._client == -1 and "getNumBodies" not in vars(a)
        c = connect()                                             # may take the freed id
        try:
            with pytest.raises(pb.error, match="Not connected"):
                a.getNumBodies()
            assert c.getNumBodies() == 0
        finally:
            c.disconnect()
    finally:
        b.disconnect()
