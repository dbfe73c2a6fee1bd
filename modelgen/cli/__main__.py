"""`python -m modelgen.cli`: the command line."""

from modelgen.cli import main

if __name__ == "__main__":  # pragma: no cover
    main()
