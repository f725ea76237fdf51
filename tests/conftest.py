"""Shared pytest options. ``--autopilot URL`` runs tests/conformance against a real PX4 SITL."""


def pytest_addoption(parser):
    parser.addoption(
        "--autopilot",
        default=None,
        help="MAVSDK URL of a running PX4 SITL, e.g. udpin://0.0.0.0:14540 (default: the emulator)",
    )
