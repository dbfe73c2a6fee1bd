"""`python -m modelgen`: the command line, as the `modelgen` script."""

from modelgen.cli import main

if __name__ == "__main__":
    main()
