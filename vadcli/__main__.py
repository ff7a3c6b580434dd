from vadcli.cli import run

run()
