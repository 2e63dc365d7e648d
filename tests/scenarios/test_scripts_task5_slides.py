"""The task-5 slide scripts refuse protocol subjects before any work."""

import pytest

from twin.errors import ForceuError


@pytest.mark.parametrize("name", ["task5_hilum_slides", "task5_slide_observable"])
def test_the_slide_scripts_refuse_protocol_subjects(load_script, name):
    pytest.importorskip("torch")
    script = load_script(name)
    with pytest.raises(ForceuError, match="101"):
        script.main(["3", "101"])
