"""One module per ``palpate`` command; each has ``add_arguments(parser)`` and ``run(args) -> int``.

Modules import their heavy dependencies (torch, pyglet, matplotlib) inside ``run`` so that
``palpate --help`` starts fast.
"""
