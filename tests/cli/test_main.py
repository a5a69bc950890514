"""The dispatcher: usage, unknown commands, user errors as one line, a closed pipe as silence."""

from __future__ import annotations

import subprocess
import sys
import textwrap

from cli.main import COMMANDS, main


def test_no_arguments_prints_usage_and_fails(capsys):
    assert main([]) == 2
    out = capsys.readouterr().out
    assert out.startswith("usage: binpick")
    assert all(name in out for name in COMMANDS)


def test_help_succeeds(capsys):
    assert main(["--help"]) == 0
    assert "commands:" in capsys.readouterr().out


def test_unknown_command_is_one_line_and_status_2(capsys):
    assert main(["frobnicate"]) == 2
    assert capsys.readouterr().err.splitlines()[0] == "binpick: unknown command 'frobnicate'"


def test_every_registered_command_module_exists_and_has_main():
    import importlib

    for module_name, _ in COMMANDS.values():
        assert callable(importlib.import_module(module_name).main), module_name


def test_a_reader_closing_the_pipe_ends_quietly():
    program = textwrap.dedent(
        """
        import sys, types
        import cli.main
        module = types.ModuleType("chatty")
        def chatty_main(argv):
            for i in range(200000):
                print("line", i)
            return 0
        module.main = chatty_main
        sys.modules["chatty"] = module
        cli.main.COMMANDS["chatty"] = ("chatty", "prints a lot")
        sys.exit(cli.main.main(["chatty"]))
        """
    )
    writer = subprocess.Popen([sys.executable, "-c", program], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert writer.stdout is not None
    writer.stdout.read(10)
    writer.stdout.close()
    _, err = writer.communicate(timeout=60)
    assert writer.returncode == 0
    assert b"Traceback" not in err, err.decode()
