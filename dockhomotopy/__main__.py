"""`python -m dockhomotopy`: the same as the `dockhomotopy` command."""

from .cli import run

if __name__ == "__main__":  # not on import (the docs build imports every module)
    run()
