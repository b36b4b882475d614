// MathJax 3 settings, read by assets/mathjax/tex-mml-chtml.js (loaded right after this file).
// pymdownx.arithmatex (generic mode) wraps every formula in an element of class "arithmatex" as
// \( ... \) or \[ ... \]; only those elements are typeset, so that code and prose are left alone.
window.MathJax = {
  tex: {
    inlineMath: [["\\(", "\\)"]],
    displayMath: [["\\[", "\\]"]],
    processEscapes: true,
    processEnvironments: true,
  },
  options: {
    ignoreHtmlClass: ".*|",
    processHtmlClass: "arithmatex",
  },
};
