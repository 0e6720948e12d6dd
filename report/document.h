// The report as a document: tables, figures and a verdict, independent of
// the output format. html_page.h renders it as HTML, datasheet_pdf.h as a
// multi-page PDF, so both outputs carry the same content.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "report/figures.h"

namespace chambercal::report {

enum class CellClass {
  kNormal,
  kPass,    // green: a passed check
  kFail,    // red: a failed check, a fit that did not converge
  kMuted,   // grey: not evaluated, not available
  kStrong,  // bold
};

struct Cell {
  std::string text;  // raw text from the data: renderers escape it
  CellClass cls = CellClass::kNormal;
  std::string href;  // optional relative link (HTML only)
};

struct Table {
  std::string title;
  std::vector<std::string> header;
  std::vector<std::vector<Cell>> rows;
  std::string note;  // shown under the table
  // Relative column widths for the PDF (empty: from the text widths).
  std::vector<double> pdf_weights;
};

// A block of the document, in reading order.
struct Block {
  enum class Kind { kHeading, kParagraph, kTable, kFigure, kPageBreak };
  Kind kind = Kind::kParagraph;
  std::string text;  // heading / paragraph
  Table table;       // kTable
  int figure = -1;   // kFigure: index into Document::figures
};

struct Document {
  std::string title;     // e.g. "IMU datasheet: unit IMU-0042"
  std::string subtitle;  // sensor profile and test summary, one line
  // Verdict badge. has_verdict false: no badge (fleet pages).
  bool has_verdict = true;
  bool pass = false;
  std::string verdict_detail;  // e.g. "2 of 17 checks failed"
  std::vector<std::string> warnings;
  std::vector<Block> blocks;
  std::vector<NamedFigure> figures;
  // Links shown in the HTML header (text, relative href), e.g. the PDF.
  std::vector<std::pair<std::string, std::string>> links;
  std::string footer;  // one line at the bottom of every page
};

// Blocks of each kind, for building Document::blocks.
inline Block Heading(std::string text) {
  Block b;
  b.kind = Block::Kind::kHeading;
  b.text = std::move(text);
  return b;
}
inline Block Paragraph(std::string text) {
  Block b;
  b.kind = Block::Kind::kParagraph;
  b.text = std::move(text);
  return b;
}
inline Block TableBlock(Table t) {
  Block b;
  b.kind = Block::Kind::kTable;
  b.table = std::move(t);
  return b;
}
inline Block PageBreak() {
  Block b;
  b.kind = Block::Kind::kPageBreak;
  return b;
}
inline Block FigureBlock(int index) {
  Block b;
  b.kind = Block::Kind::kFigure;
  b.figure = index;
  return b;
}

}  // namespace chambercal::report
