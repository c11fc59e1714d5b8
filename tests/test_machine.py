"""``twin.machine``: the first processor's fields, flags and model name from ``/proc/cpuinfo``."""
import pytest

from twin import machine

CPUINFO = """processor\t: 0
vendor_id\t: AuthenticAMD
cpu family\t: 25
model name\t: AMD EPYC 7B13
flags\t\t: fpu sse2 avx2 fma
bugs\t\t: sysret_ss_attrs

processor\t: 1
model name\t: another one
flags\t\t: fpu avx512f
"""


@pytest.fixture
def cpuinfo(tmp_path, monkeypatch):
    """``/proc/cpuinfo`` replaced by a file of the test's (``CPUINFO``), its reading forgotten
    before and after."""
    f = tmp_path / "cpuinfo"
    f.write_text(CPUINFO)
    monkeypatch.setattr(machine, "CPUINFO", f)
    machine.cpu_fields.cache_clear()
    yield f
    machine.cpu_fields.cache_clear()


def test_the_first_processors_fields_flags_and_model(cpuinfo):
    assert machine.cpu_fields()["cpu family"] == "25"
    assert machine.cpu_flags() == {"fpu", "sse2", "avx2", "fma"}
    assert machine.cpu_model() == "AMD EPYC 7B13"


def test_no_cpuinfo_gives_nothing_and_the_default(cpuinfo):
    cpuinfo.unlink()
    assert machine.cpu_fields() == {} and machine.cpu_flags() == set()
    assert machine.cpu_model() is None and machine.cpu_model("x86_64") == "x86_64"


def test_the_fields_are_read_once_and_cannot_be_changed_by_a_caller(cpuinfo):
    fields = machine.cpu_fields()
    cpuinfo.write_text("model name\t: changed\n")
    assert machine.cpu_model() == "AMD EPYC 7B13"     # the first reading is kept
    with pytest.raises(TypeError):
        fields["model name"] = "changed"       # shared by every caller: read-only
