"""An automatic mask the segmentation doubts (issue 28, point 4): stored with its confidence and
reasons, no score until a reviewer saves a mask, listed as outstanding, first on the review page."""

from __future__ import annotations

from skingrip_cli.imaging.segment import Confidence
from skingrip_cli.study import images as IS
from skingrip_cli.study.completeness import open_items, summary_text
from skingrip_cli.study.scoring import Unscored, outstanding, rescore
from skingrip_cli.study.study import open_study
from skingrip_cli.usecases.review import ReviewSession
from test_label_import import draw, image_study

DOUBT = Confidence(0.3, ("the limb is in pieces, 1 of them off its axis",))


def _after_images(root, doubted_view: str):
    """The after images of slot 1, each with its automatic mask; ``doubted_view``'s doubted."""
    with open_study(root) as s:
        for view in ("top", "side", "bottom"):
            img, mask = draw("after", view)
            row = IS.add_image(s, "P01", 1, 1, view, "after", img, camera_source=f"test:{view}",
                               camera_settings={"width": img.shape[1], "height": img.shape[0]})
            IS.add_mask(s, row.id, mask, "automatic", confidence=DOUBT if view == doubted_view else Confidence(1.0, ()))
        return rescore(s, "P01", 1, 1)


def test_a_doubted_mask_waits_for_a_reviewer_and_is_reviewed_first(tmp_path):
    root = image_study(tmp_path / "study", after=False)
    scored, unscored = _after_images(root, "side")
    assert sorted(v.view for v in scored) == ["bottom", "top"]  # the trusted views are scored at once
    [why] = [u for u in unscored if u.view == "side"]
    assert isinstance(why, Unscored) and why.doubtful and "doubtful" in why.reason and "off its axis" in why.reason
    with open_study(root) as s:
        assert s.conn.execute("SELECT COUNT(*) FROM cleaning_scores WHERE source='automatic' AND view='side'").fetchone()[0] == 0
        [(conf, doubts)] = s.conn.execute("SELECT m.confidence, m.doubts FROM masks m JOIN images i ON i.id = m.image_id "
                                          "WHERE i.view='side' AND i.phase='after'").fetchall()
        assert conf == 0.3 and "off its axis" in doubts
        assert [(o.view, o.what) for o in outstanding(s, "P01")] == [
            ("side", "a reviewed mask (the automatic one is doubtful: skingrip label)")]
        # what is still open for the participant (study status, the session's end): a review, not an image to take
        [item] = [i for i in open_items(s, "P01") if i.view == "side"]
        assert (item.kind, item.items, item.command) == ("review", (), "skingrip label --reviewer NAME")
        assert "1 view whose automatic mask is doubtful, to review (skingrip label)" in summary_text([item])
    review = ReviewSession(root, "Ann")
    try:
        pairs = review.state()["pairs"]
        assert [p["view"] for p in pairs][0] == "side" and pairs[0]["doubtful"]  # the doubted pair first
        assert pairs[0]["after"]["doubts"] == list(DOUBT.reasons) and not pairs[1]["doubtful"]
    finally:
        review.close()
    # the reviewer saves masks for the side view: its score now counts (a reviewed one)
    with open_study(root) as s:
        for phase in ("before", "after"):
            [img] = [i for i in IS.current_images(s, "P01", 1, 1) if i.view == "side" and i.phase == phase]
            IS.add_mask(s, img.id, draw(phase, "side")[1], "reviewed", reviewer="Ann")
        scored, _ = rescore(s, "P01", 1, 1, views=("side",))
        assert [(v.source, v.reviewer) for v in scored] == [("reviewed", "Ann")]
        assert outstanding(s, "P01") == []
