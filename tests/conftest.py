def pytest_addoption(parser):
    parser.addoption("--regen-golden", action="store_true", default=False,
                     help="tests/golden: render the reference frames again and store them (make golden)")
