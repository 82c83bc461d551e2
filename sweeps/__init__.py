"""The sweep scripts of the paper's figures; installed as ``helijax.sweeps`` (see pyproject.toml).

Each script is run as a program (``python sweeps/NAME.py --out F.h5``) or
loaded by ``helijax reproduce``; nothing imports this package.
"""
