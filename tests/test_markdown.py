"""The one Markdown table writer of the reports and the studies' tables."""

import pytest

from symlearn_ros.markdown import markdown_table


def test_a_table_is_a_title_row_a_separator_and_one_line_per_row():
    lines = markdown_table(["update", "reward"], [[0, -1.5], ["1", "-0.25"]])
    assert lines == ["| update | reward |", "|---|---|", "| 0 | -1.5 |", "| 1 | -0.25 |"]


def test_rows_may_be_any_iterable_and_none_gives_the_head_alone():
    assert markdown_table(["a"], (row for row in [["x"], ["y"]]))[2:] == ["| x |", "| y |"]
    assert markdown_table(["a", "b", "c"], []) == ["| a | b | c |", "|---|---|---|"]


def test_a_bar_in_a_cell_is_escaped_so_it_does_not_split_the_cell():
    lines = markdown_table(["KL(new||old)", "|change|"], [["a | b", ""]])
    assert lines[0] == r"| KL(new\|\|old) | \|change\| |"
    assert lines[2] == r"| a \| b |  |"
    # Every line has as many unescaped bars as a two-column row: three.
    assert [line.replace(r"\|", "").count("|") for line in lines] == [3, 3, 3]


def test_a_row_of_the_wrong_length_is_refused_with_its_index_and_both_counts():
    with pytest.raises(ValueError, match=r"row 1 of a markdown table has 3 cells, the header 2"):
        markdown_table(["a", "b"], [["1", "2"], ["1", "2", "3"]])
    with pytest.raises(ValueError, match="row 0 .* 1 cells, the header 2"):
        markdown_table(["a", "b"], [["1"]])


def test_a_line_break_in_a_cell_and_a_table_without_columns_are_refused():
    with pytest.raises(ValueError, match="cannot hold a line break"):
        markdown_table(["a"], [["two\nlines"]])
    with pytest.raises(ValueError, match="cannot hold a line break"):
        markdown_table(["a\r"], [])
    with pytest.raises(ValueError, match="at least one column"):
        markdown_table([], [])
