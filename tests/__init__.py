"""Test package: makes ``from tests.conftest import ...`` work under plain ``pytest`` too."""
