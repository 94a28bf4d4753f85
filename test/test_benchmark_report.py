"""The benchmarks' shared command line and writers, on a benchmark that measures nothing."""

import json

from benchmarks import report


def test_a_benchmark_writes_its_json_and_its_markdown_page_with_the_run(tmp_path, capsys):
    def measure(options):
        report.print_table('Cases | rates', ['case', 'RMS |e| um'], [['nominal', '0.18']])
        report.print_note(f'size {options.size}')
        return {'benchmark': 'example', 'quick': options.quick}

    output, page = tmp_path / 'example.json', tmp_path / 'example.md'
    result = report.command_line(
        'example', 'An example.\n\nMore.', measure,
        ['--quick', '--size', '3', '--output', output, '--markdown', page],
        quick='nothing', options=lambda parser: parser.add_argument('--size', type=int))
    assert result == {'benchmark': 'example', 'quick': True}
    written = json.loads(output.read_text())
    assert written['quick'] is True and written['run']['machine']['cores'] >= 1
    text = page.read_text()
    assert text.startswith('# Benchmark `example`\n\nAn example.\n')
    assert (f'| command | `python -m benchmarks example --quick --size 3 --output {output} '
            f'--markdown {page}` |') in text
    assert '**Cases | rates**\n\n| case | RMS \\|e\\| um |\n|---|---|\n| nominal | 0.18 |' in text
    assert '\nsize 3\n' in text
    assert 'Cases | rates' in capsys.readouterr().out


def test_without_markdown_only_the_json_is_written(tmp_path):
    report.command_line('example', 'An example.', lambda options: {}, ['--output',
                        tmp_path / 'example.json'], quick='nothing')
    assert [path.name for path in tmp_path.iterdir()] == ['example.json']


def test_markdown_alone_writes_the_benchmarks_page_in_docs(tmp_path, monkeypatch):
    assert report.PAGES == report.REPO / 'docs' / 'benchmarks'
    monkeypatch.setattr(report, 'PAGES', tmp_path / 'pages')
    report.command_line('example', 'An example.', lambda options: {},
                        ['--output', tmp_path / 'example.json', '--markdown'], quick='nothing')
    assert (tmp_path / 'pages' / 'example.md').read_text().startswith('# Benchmark `example`')
