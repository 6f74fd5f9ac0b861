"""The learner's README holds the parameter and component tables the code gives."""
from conftest import REPO

from g2p_learner.config_yaml import TABLES, fill_readme


def test_the_readme_tables_are_the_codes():
    text = (REPO / "g2p_learner" / "README.md").read_text()
    assert text == fill_readme(text), "regenerate with: python -m g2p_learner.config_yaml --readme"
    for name in TABLES:
        assert f"<!-- end {name} -->" in text
    assert "`maps.hidden`" in text and "`preset`" in text and "| task_memory |" in text
