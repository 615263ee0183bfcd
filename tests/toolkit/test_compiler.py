"""toolkit.compiler: the compiler as a child that Ctrl-C stops, its temporaries in the build folder."""

from toolkit.compiler import run_compiler


def test_the_compilers_temporaries_go_beside_its_output(tmp_path):
    """gcc writes its intermediate files (ccXXXX.s, .o) to TMPDIR: there, a compiler killed
    with its children leaves them in the caller's build folder, which goes with the build."""
    build = tmp_path / "build"
    build.mkdir()
    cc = tmp_path / "cc"
    cc.write_text('#!/bin/sh\nprintf "%s" "$TMPDIR"\n')
    cc.chmod(0o755)
    proc = run_compiler([str(cc), "unit.c", "-o", str(build / "lib.so")])
    assert proc.returncode == 0 and proc.stdout == str(build)
    assert run_compiler([str(cc), "--version"]).returncode == 0  # no output file: the environment as it is
