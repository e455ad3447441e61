# Build report.pdf from report.tex and the generated tables/figures in generated/.
#
#   make            the report; runs the full study first if generated/ is missing
#   make QUICK=1    same, but the study (if it must run) is `reproduce.py --quick`
#   make study      (re)run or resume the study and regenerate generated/ (QUICK=1 works too)
#   make clean      remove LaTeX's auxiliary files and the PDF
#   make distclean  also remove generated/
#
# generated/ is written only by toolkit.report.paper (through studies/reproduce.py); never edit it.

PYTHON  ?= ../.venv/bin/python
LATEXMK ?= latexmk
GEN     := generated
STUDY   := $(PYTHON) ../studies/reproduce.py $(if $(QUICK),--quick) --report-dir $(CURDIR)/$(GEN) $(STUDY_ARGS)
# numbers.tex stands for all generated files (the report generator writes them together)
STAMP   := $(GEN)/numbers.tex

.PHONY: all study tex clean distclean

all: report.pdf

$(STAMP):
	$(STUDY)

study:
	$(STUDY)

tex:
	sh ./install-tex.sh

report.pdf: report.tex $(wildcard *-section.tex) $(STAMP) $(wildcard $(GEN)/*.tex $(GEN)/*.pdf $(GEN)/*/*.tex $(GEN)/*/*.pdf) | tex
	$(LATEXMK) -pdf -interaction=nonstopmode -halt-on-error -file-line-error report.tex

clean:
	-$(LATEXMK) -C report.tex
	rm -f report.pdf

distclean: clean
	rm -rf $(GEN)
