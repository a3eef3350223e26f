"""The specs' worked frames, as raw bytes, for every test that decodes them: Marvelmind
(``specs/marvelmind.md`` §7, E1...E11) and Horizon (``specs/husky-base.md`` §7, H, J, K, I)."""

from __future__ import annotations

__all__ = [
    "ACK_BAD_TYPE",
    "ACK_OK",
    "E1",
    "E1B",
    "E2",
    "E2_OLD",
    "E3",
    "E3B",
    "E4",
    "E4_SPEED",
    "E5",
    "E6",
    "E7",
    "E8",
    "E9",
    "E10",
    "E11",
    "FRAME_H",
    "FRAME_J",
    "FRAME_K",
]

H = bytes.fromhex

# -- Marvelmind (bytes) ------------------------------------------------------------------------
E1 = H("FF 47 11 00 16 40 E2 01 00 D2 04 00 00 C9 FD FF FF 2C 01 00 00 02 07 D2 04 0F 00 35 99")
E1B = H("FF 47 11 00 16 BD E2 01 00 00 00 00 00 00 00 00 00 00 00 00 00 03 07 00 20 0F 00 47 DB")
E2 = H("FF 47 01 00 10 40 E2 01 00 7B 00 C7 FF 1E 00 02 07 00 20 0F 00 BD 0C")
E2_OLD = H("FF 47 01 00 10 00 19 00 00 7B 00 C7 FF 1E 00 00 07 00 20 00 00 33 6C")
E3 = H("FF 47 02 00 21 04 01 00 00 00 00 B4 00 00 02 F4 01 00 00 B4 00 00 03 F4 01 90 01 B4 00 00"
       "04 00 00 90 01 B4 00 00 D8 8F")
E3B = H("FF 47 12 00 39 04 01 00 00 00 00 00 00 00 00 08 07 00 00 00 02 88 13 00 00 00 00 00 00 08 07"
        "00 00 00 03 88 13 00 00 A0 0F 00 00 0D 07 00 00 00 04 F4 FF FF FF A0 0F 00 00 08 07 00 00 00 AE 5C")
E4 = H("FF 47 81 00 1A FA F4 51 C2 8C 01 00 00 D2 04 00 00 C9 FD FF FF 2C 01 00 00 02 07 0F 1E 0C 00 D6 6E")
E4_SPEED = H("FF 47 81 00 21 FA F4 51 C2 8C 01 00 00 D2 04 00 00 C9 FD FF FF 2C 01 00 00 02 07 0F 1E 0C 00"
             "01 FA 00 9C FF 00 00 AD D6")
E5 = H("FF 47 04 00 20 07 01 29 09 00 00 00 02 AC 0F 00 00 00 03 BE 14 00 00 00 04 00 00 00 00 01"
       "40 E2 01 00 0F 00 00 5B 85")
E6 = H("FF 47 06 00 10 93 0F C2 07 00 00 00 00 00 00 00 00 00 00 00 00 95 F2")
E7 = H("FF 47 07 00 10 07 57 00 00 00 00 00 00 00 00 00 00 00 00 00 00 56 DE")
E8 = H("FF 47 05 00 2A D2 04 00 00 C9 FD FF FF 2C 01 00 00 10 27 00 00 00 00 00 00 64 00 CE FF 00 00"
       "00 00 00 00 00 00 07 00 40 E2 01 00 00 00 00 00 21 BA")
E9 = H("FF 47 03 00 20 0C 00 F8 FF EA 03 03 00 FE FF 01 00 96 00 E2 FF A4 01 07 00 00 00 00 00 40 E2"
       "01 00 00 00 00 00 A2 16")
E10 = H("FF 4A 01 02 0C 06 00 03 FA 00 88 FF 00 00 00 00 00 FB 4D")
E11 = H("FF 4A 80 02 0C FA F4 51 C2 8C 01 00 00 01 02 03 04 CB B8")

# -- Horizon (hex text, as the spec prints them) -----------------------------------------------
FRAME_H = "AA 18 E7 00 40 E2 01 00 00 00 88 55 02 D2 04 00 00 0C FE FF FF F4 01 06 FF 6F E6"
FRAME_J = "AA 0D F2 00 88 13 00 00 00 10 80 55 08 00 2D 28"
FRAME_K = ("AA 26 D9 00 60 EA 00 00 00 04 80 55 60 EA 00 00 03 01 0A EC 09 EA 09 03 78 00 37 00 3C 00 04"
           " 4E 0C 80 0C 6D 0B B8 0B 6B 66")
ACK_OK = "AA 0D F2 00 00 00 00 00 00 00 02 55 00 00 4B 45"
ACK_BAD_TYPE = "AA 0D F2 00 00 00 00 00 00 03 02 55 02 00 FB CD"
