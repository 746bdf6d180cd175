"""Write the shipped vehicle profiles as YAML files (``flightops/data/vehicles/NAME.yaml``).

The figures of the three shipped profiles are derived in :mod:`flightops.vehicle.profiles` (the
firmware's gains converted to SI, the allocator's torque per unit, ...), with their sources cited
there. This tool writes each as the profile file a user copies and edits; ``tests/test_vehicle_files.py``
checks that every shipped file loads back to exactly the derived profile, so run this after
changing a derivation::

    python tools/write_vehicle_profiles.py
"""

from __future__ import annotations

import sys

from flightops.vehicle.profile_files import shipped_profile_path, write_profile
from flightops.vehicle.profiles import PROFILES

HEADER = ("flightops vehicle profile: {name}. SI units (angles in degrees).\n"
          "Written by tools/write_vehicle_profiles.py from flightops/vehicle/profiles.py, where each figure's\n"
          "derivation and source is given. Copy this file to describe your own vehicle:\n"
          "  flightops control my_vehicle.yaml;  vehicle: {{profile: my_vehicle.yaml}} in a mission spec;\n"
          "  flightops fly ... --vehicle my_vehicle.yaml")


def main() -> int:
    for name, profile in PROFILES.items():
        path = write_profile(profile, shipped_profile_path(name), HEADER.format(name=name))
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
