"""Text maps: parsing, emitting, and errors that name the line and column."""

import pytest

from rilnav.env.layouts import LayoutError, format_layout, parse_layout

MAP = """\
A...X
.XX.o
o...G
"""


def test_parse_finds_every_piece():
    layout = parse_layout(MAP)
    assert (layout.height, layout.width) == (3, 5)
    assert layout.start == (0, 0) and layout.goal == (2, 4)
    assert layout.obstacles == ((0, 4), (1, 1), (1, 2))
    assert layout.movers == ((1, 4), (2, 0))
    assert layout.obstacle_mask().sum() == 3


def test_emit_round_trips():
    layout = parse_layout(MAP)
    assert format_layout(layout) == MAP.strip()
    assert parse_layout(format_layout(layout)) == layout


def test_indentation_and_blank_edges_are_ignored():
    assert parse_layout("\n\n    A.G\n    ...\n\n") == parse_layout("A.G\n...")


@pytest.mark.parametrize(
    "text, expected",
    [
        ("A.G\n.#.", ["line 2, column 2", "'#'", "allowed"]),
        ("...\n.G.", ["no start 'A'"]),
        ("A..\n...", ["no goal 'G'"]),
        ("A.A\n..G", ["line 1, column 3", "second 'A'", "line 1, column 1"]),
        ("A.G\nG..", ["line 2, column 1", "second 'G'"]),
        ("A..\n..\n..G", ["line 2", "ragged", "2 cells", "3"]),
        ("A.X..\nXX.X.\n..X.G", ["line 3, column 5", "not reachable", "line 1, column 1"]),
        ("", ["empty"]),
        ("A..\n\n..G", ["line 2", "empty row"]),
    ],
)
def test_errors_name_the_problem(text, expected):
    with pytest.raises(LayoutError) as error:
        parse_layout(text)
    for part in expected:
        assert part in str(error.value)


def test_error_is_a_value_error():
    assert issubclass(LayoutError, ValueError)
