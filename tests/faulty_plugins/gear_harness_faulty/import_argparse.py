"""A plugin module that parses the command line when imported, as a script turned plugin may (issue 20,
item 2): under ``gear-harness run …`` its parser refuses the arguments and exits 2."""

import argparse

argparse.ArgumentParser(prog="some-plugin", description="a script that parses its arguments at import").parse_args()
METHOD = None
