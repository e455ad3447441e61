# Build report.pdf from report.tex and the generated tables/figures in generated/.
#
#   make            the report; runs the full study first if generated/ is missing
#   make QUICK=1    same, but the study (if it must run) is `reproduce.py --quick`
#   make study      (re)run or resume the study and regenerate generated/ (QUICK=1 works too)
#   make clean      remove LaTeX's auxiliary files and the PDF
#   make distclean  also remove generated/
#
# generated/ is written only by the studies' report generators (toolkit.report.paper through
# studies/reproduce.py; generated/<study>/ by the other studies, e.g. studies/analysis.py); never edit it.

PYTHON  ?= ../.venv/bin/python
LATEXMK ?= latexmk
GEN     := generated
STUDY   := $(PYTHON) ../studies/reproduce.py $(if $(QUICK),--quick) --report-dir $(CURDIR)/$(GEN) $(STUDY_ARGS)
# numbers.tex stands for all generated files (the report generator writes them together)
STAMP   := $(GEN)/numbers.tex
# The list of generated files, rewritten only when it changes. report.tex includes a study's
# section through \IfFileExists, and latexmk records only the files that existed at its last run:
# a section that appears (or goes) changes no file latexmk knows, so it would say "Nothing to do".
# A changed list makes the next build pass -g (one forced LaTeX run, then latexmk's own reruns);
# otherwise latexmk decides alone, so an unchanged report is not rebuilt.
FILES   := .generated-files

.PHONY: all study tex clean distclean FORCE

all: report.pdf

$(STAMP):
	$(STUDY)

study:
	$(STUDY)

tex:
	sh ./install-tex.sh

# listed when the recipe runs (after a study this make ran), not when the Makefile is read
$(FILES): FORCE | $(STAMP)
	@find $(GEN) -type f \( -name '*.tex' -o -name '*.pdf' \) | LC_ALL=C sort > $@.new
	@if cmp -s $@.new $@; then rm -f $@.new; else mv -f $@.new $@; fi

# latexmk compares contents: after its "Nothing to do" (a study rewrote its files unchanged) the
# PDF is current, and the touch tells make so (else make would ask latexmk again at every build)
report.pdf: report.tex $(wildcard *-section.tex) $(STAMP) $(FILES) $(wildcard $(GEN)/*.tex $(GEN)/*.pdf $(GEN)/*/*.tex $(GEN)/*/*.pdf) | tex
	$(LATEXMK) $(if $(filter $(FILES),$?),-g) -pdf -interaction=nonstopmode -halt-on-error -file-line-error report.tex
	@touch report.pdf

clean:
	-$(LATEXMK) -C report.tex
	rm -f report.pdf $(FILES) $(FILES).new

distclean: clean
	rm -rf $(GEN)
