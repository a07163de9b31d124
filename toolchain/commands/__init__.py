"""One module per CLI subcommand; each exposes `register(subparsers)`.

Modules import their heavy dependencies (torch, h5py) inside the handler, so that
`snn-deploy --help` stays fast.
"""
