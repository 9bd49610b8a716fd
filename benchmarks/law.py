"""Cost of one control-law evaluation: arm (11)/(23) and unicycle (30).

Each figure is the median over 15 batches; the baseline (the same arm law in numpy)
is measured in the same run, and the ratio is baseline / ours.
Run: ``.venv/bin/python benchmarks/law.py``
"""

from __future__ import annotations

import numpy as np

from _timing import per_call_us, row
from taylor_npc.control.arm_model import ArmParameters
from taylor_npc.control.law_arm import ArmLaw
from taylor_npc.control.law_unicycle import UnicycleLaw, printed_law_30


def main() -> None:
    p = ArmParameters()
    law = ArmLaw(p, 0.01, 2e2, 2e2, 1e-8)
    law_i = ArmLaw(p, 0.01, 2e2, 2e2, 1e-8, Q0=1e4)
    x, qr, qd, qdd, e0 = [0.1, 0.2, 0.3, 0.4], [0.5, 0.6], [0.1, 0.1], [1.0, 1.0], [0.01, 0.02]
    xa, qra, qda, qdda = map(np.asarray, (x, qr, qd, qdd))
    n = 20000
    base = per_call_us(lambda: law.torque_numpy(xa, qra, qda, qdda), n // 10)
    arm = per_call_us(lambda: law.torque(x, qr, qd, qdd, None), n)
    arm_i = per_call_us(lambda: law_i.torque(x, qr, qd, qdd, e0), n)
    uni = UnicycleLaw(0.01, 1e4, 1e-7)
    Q, R = 1e4 * np.eye(3), 1e-7 * np.eye(2)
    Z, Zr, Zrd = [0.0, 4.0, -3.0], [0.0, 0.0, 0.0], [15.0, 0.0, 4.0]
    uni_np = per_call_us(lambda: printed_law_30(0.01, Q, R, 0.5, Z, Zr, Zrd), n // 10)
    uni_t = per_call_us(lambda: uni.control(Z, Zr, Zrd), n)
    print("control-law evaluation (median per call)")
    print(row("arm law (11), numpy baseline", base, "us"))
    print(row("arm law (11), plain floats", arm, "us", base / arm, "target <= 2 us"))
    print(row("arm law (23) with integral action", arm_i, "us", base / arm_i))
    print(row("unicycle law (30), numpy baseline", uni_np, "us"))
    print(row("unicycle law (30), plain floats", uni_t, "us", uni_np / uni_t))


if __name__ == "__main__":
    main()
