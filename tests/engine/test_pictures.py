"""Pictures: the distance matrix, the keyframe-occurrence graph and the contact sheet."""
import cv2
import numpy as np

from keypose.engine.frames import open_frames
from keypose.engine.keyframes import select_keyframes
from keypose.engine.pictures import KEY_COLOUR, contact_sheet, matrix_image, occurrence_graph, similarity_order


def block_D(labels):
    labels = np.asarray(labels)
    return (labels[:, None] != labels[None, :]).astype(np.float32)


def test_matrix_image_dark_where_similar_and_marks_keyframes(tmp_path):
    labels = [0] * 50 + [1] * 50 + [0] * 100
    D = block_D(labels)
    img = matrix_image(D, keyframes=[10, 60], path=tmp_path / "m.png", max_size=200)
    back = cv2.imread(str(tmp_path / "m.png"))
    np.testing.assert_array_equal(back, img)
    margin = img.shape[0] - 200
    at = lambda i, j: img[margin + i, margin + j]  # noqa: E731 (row i, column j at scale 1)
    assert at(20, 20).max() < 20 and at(20, 170).max() < 20   # pose 0 vs pose 0: black
    assert at(20, 70).min() > 235                               # pose 0 vs pose 1: white
    for k in (10, 60):                                          # red ticks on both edges
        assert tuple(img[2, margin + k]) == KEY_COLOUR and tuple(img[margin + k, 2]) == KEY_COLOUR


def test_similarity_order_puts_similar_keyframes_together():
    # Frames 0 and 2 are one pose, 1 and 3 another, 4 a third close to the second.
    x = np.array([0.0, 10.0, 0.2, 10.1, 11.0])
    D = np.abs(x[:, None] - x[None, :])
    order = list(similarity_order(D, np.arange(5)))
    pos = {f: order.index(f) for f in range(5)}
    assert abs(pos[0] - pos[2]) == 1 and abs(pos[1] - pos[3]) == 1
    assert pos[4] in (0, 4)  # the odd one out sits at an end, next to its nearest pose


def test_occurrence_graph_marks_each_frame_on_its_keyframe_row(tmp_path):
    labels = [0] * 40 + [1] * 30 + [0] * 30
    D = block_D(labels)
    ks = select_keyframes(D, beta=0.5, T=5)
    img = occurrence_graph(ks, D, path=tmp_path / "o.png", width=500, row=20)
    assert (tmp_path / "o.png").exists()
    # Row y of keyframe r is top + r * row + row / 2; the mark of frame i is dark there.
    order = similarity_order(D, ks.frames)
    rank = np.empty(len(order), int)
    rank[order] = np.arange(len(order))
    for i in (5, 50, 90):
        x = 60 + int((i + 0.5) * 500 / 100)
        y_own = 10 + rank[ks.assign[i]] * 20 + 10
        y_other = 10 + rank[1 - ks.assign[i]] * 20 + 10
        assert img[y_own, x].max() < 80
        assert img[y_other, x].min() > 200


def test_contact_sheet_crops_the_subject(tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    head = np.zeros((4, 2))
    feet = np.zeros((4, 2, 2))
    for i in range(4):
        img = np.full((180, 320, 3), 255, np.uint8)
        x = 60 + 60 * i
        cv2.rectangle(img, (x - 10, 40), (x + 10, 140), (0, 0, 200), -1)  # a red "person"
        cv2.imwrite(str(folder / f"{i:05d}.png"), img)
        head[i] = (x, 45)
        feet[i] = [(x - 5, 140), (x + 5, 140)]
    src = open_frames(folder)
    sheet = contact_sheet(src, [1, 3], head, feet, path=tmp_path / "s.png", cell=(100, 150), columns=2)
    assert sheet.shape == (150 + 16, 200, 3)
    for c in range(2):  # the person is at the centre of each thumbnail
        centre = sheet[75, c * 100 + 50]
        assert centre[2] > 150 and centre[0] < 60
    assert (tmp_path / "s.png").exists()
