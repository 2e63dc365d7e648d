"""The HTML report embeds videos up to a byte budget and links the rest from their files."""

from scenarios.report.render import Section, Video, to_html


def test_videos_are_embedded_within_the_budget_and_linked_beyond_it(tmp_path):
    (tmp_path / "videos").mkdir()
    for name, size in (("a.mp4", 600), ("b.mp4", 600), ("c.mp4", 300)):
        (tmp_path / "videos" / name).write_bytes(bytes(size))
    section = Section("Episode videos", [Video(f"videos/{n}", n) for n in ("a.mp4", "b.mp4", "c.mp4")])
    page = to_html("t", [section], tmp_path, inline_video_bytes=1000)
    assert page.count('src="data:video/mp4;base64,') == 2  # a (600) and then c (300) fit, b would not
    assert 'src="videos/b.mp4"' in page
    assert page.count('<a href="videos/') == 3  # every video keeps its file link
    assert to_html("t", [section], tmp_path).count("data:video/mp4") == 3  # the default budget holds all three
