"""``python -m cutlab``: the same as the ``cutlab`` command."""

from cutlab.entry import main

main()
