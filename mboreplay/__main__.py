"""`python -m mboreplay`: the same as the `mboreplay` console script."""

from mboreplay.cli import main

if __name__ == "__main__":
    main()
