from kbt.cli import run

run()
