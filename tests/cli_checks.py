"""What the tests of refusals check of the command line: one line and exit 2, no traceback."""

from sigmascope import cli


def one_line_exit_2(capsys, argv) -> str:
    """Run the CLI in-process; it must exit 2 with one line on stderr and no traceback; that line."""
    code = cli.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, (argv, err)
    assert len(err) == 1 and err[0].startswith("sigmascope: error:"), err
    return err[0]
