"""What the corrected gradient does to the checks it must not spoil: the
Martin & Moyce front at a/l0 = 40 and the still tank (``hydrostatic_2d``,
l0 = 5 mm, 2 s), with (2) and with ``numerics.gradient = "corrected"``
(``emps_jax.validation``), float64.

    python experiments/loads/gradient_checks.py

Writes results/gradient_checks.json and .md.
"""

from __future__ import annotations

import json
from pathlib import Path

from emps_jax import validation

OUT = Path(__file__).parent / "results"


def main() -> None:
    rows = []
    for gradient in ("paper", "corrected"):
        sets = [f"numerics.gradient='{gradient}'"]
        T, Z, _, _ = validation.front_history(40, "float64", overrides=sets)
        rms0, rms, shift = validation.martin_moyce_errors(T, Z, 0.25)
        still = validation.hydrostatic(["numerics.l0=0.005", "time.t_end=2.0", *sets])
        rows.append(
            {
                "gradient": gradient,
                "martin_moyce_rms_no_shift": rms0,
                "martin_moyce_rms_shifted": rms,
                "martin_moyce_shift": shift,
                "floor_pressure_error": still["p_floor_error"],
                "max_speed_over_sqrt_gH": still["max_speed_over_sqrt_gH"],
            }
        )
        print(rows[-1], flush=True)
    (OUT / "gradient_checks.json").write_text(json.dumps(rows, indent=1))
    lines = [
        "The gradient against the checks it must keep (float64; `gradient_checks.py`):",
        "",
        "| gradient | Martin & Moyce a/l0 = 40, RMS (shifted, shift) | still tank: floor "
        "pressure | largest speed / sqrt(gH) |",
        "|---|---|---|---|",
    ]
    lines += [
        f"| {r['gradient']} | {r['martin_moyce_rms_no_shift']:.3f} "
        f"({r['martin_moyce_rms_shifted']:.3f}, {r['martin_moyce_shift']:.3f}) "
        f"| {100 * r['floor_pressure_error']:+.1f} % | {r['max_speed_over_sqrt_gH']:.2g} |"
        for r in rows
    ]
    (OUT / "gradient_checks.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
