"""Hardware drivers for huskyloc: Husky bases, the Marvelmind beacon and cameras.

Each device family is split into a pure *codec* (bytes <-> frozen dataclasses, no I/O), a
*transport* (pyserial ``serial_for_url``, python-can ``Bus``, OpenCV ``VideoCapture``) and a
*device* facade implementing one of the abstract contracts in :mod:`drivers.contracts`.
``drivers/fake`` holds wire-level fakes and ``drivers/sim`` the MuJoCo world behind all three.

This package never imports ``huskyloc``; backends are imported lazily by name
(:mod:`drivers.registry`).
"""

__all__: list[str] = []
