"""``python -m llmforage.cli``: the ``llmforage`` command."""

from llmforage.cli import main

if __name__ == "__main__":  # pragma: no cover
    main()
