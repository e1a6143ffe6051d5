"""The Khepera robot: its constants, a PyBullet simulation and the one robot interface.

Everything above this package (``learning``, ``hil``, ``scripts``) talks to a robot through
:class:`khepera.interface.Robot`; nothing here imports from those packages.
"""

__version__ = "0.2.0"
