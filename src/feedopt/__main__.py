"""`python -m feedopt`: the same as the `feedopt` command."""
from .cli import main

if __name__ == "__main__":
    main()
