// Scroll cues for the book's wide content (see book-layout.css).
//
// * An inline formula wider than its whole line gets the class lm-wide-inline: it then
//   scrolls in its own box instead of running past the edge of the page.
// * Every box that scrolls sideways (display math, a wide table, such a formula) gets
//   lm-scrolls while its content is wider than the box, and lm-more-left/lm-more-right
//   while there is more of it to that side: the CSS fades the content out there.
// Recomputed after MathJax has typeset, on resize, and when a dropdown opens.
(() => {
  "use strict";
  const BOXES = [
    'article mjx-container[display="true"]',
    "article mjx-container.lm-wide-inline",
    "article .pst-scrollable-table-container",
  ].join(", ");

  function blockOf(el) {
    for (let a = el.parentElement; a; a = a.parentElement) {
      if (!getComputedStyle(a).display.startsWith("inline")) return a;
    }
    return document.body;
  }

  function markWideInline() {
    const inline = document.querySelectorAll('article mjx-container:not([display="true"])');
    inline.forEach((m) => m.classList.remove("lm-wide-inline"));
    inline.forEach((m) => {
      const width = m.getBoundingClientRect().width;
      if (width === 0) return; // inside a closed dropdown: done when it opens
      const block = blockOf(m);
      const style = getComputedStyle(block);
      const room = block.clientWidth - parseFloat(style.paddingLeft) - parseFloat(style.paddingRight);
      if (width > room + 1) m.classList.add("lm-wide-inline");
    });
  }

  function cue(box) {
    const more = box.scrollWidth - box.clientWidth > 1;
    box.classList.toggle("lm-scrolls", more);
    box.classList.toggle("lm-more-left", more && box.scrollLeft > 1);
    box.classList.toggle("lm-more-right",
      more && box.scrollLeft + box.clientWidth < box.scrollWidth - 1);
  }

  // A box whose content scrolls must be reachable by keyboard (WCAG 2.1.1): one with no
  // focusable element inside becomes focusable itself, so the arrow keys scroll it.
  // The theme gives code blocks tabindex="-1" (focusable by script only), which a keyboard
  // user cannot reach: a block that scrolls by even one pixel gets "0".
  const FOCUSABLE = 'a[href], button, input, select, textarea, [tabindex]:not([tabindex="-1"])';
  function keyboardScroll() {
    document.querySelectorAll("article *").forEach((el) => {
      if (el.matches(FOCUSABLE)) return;
      const style = getComputedStyle(el);
      const scrolls = (/(auto|scroll)/.test(style.overflowX) && el.scrollWidth > el.clientWidth) ||
        (/(auto|scroll)/.test(style.overflowY) && el.scrollHeight > el.clientHeight);
      if (scrolls && !el.querySelector(FOCUSABLE)) el.setAttribute("tabindex", "0");
    });
  }

  function refresh() {
    markWideInline();
    document.querySelectorAll(BOXES).forEach((box) => {
      cue(box);
      if (!box.dataset.lmCue) {
        box.dataset.lmCue = "1";
        box.addEventListener("scroll", () => cue(box), { passive: true });
      }
    });
    keyboardScroll();
    document.documentElement.dataset.lmLayout = "done";
  }

  window.lmLayoutRefresh = refresh; // for the browser test: lay out now, without a timer

  let timer = null;
  function later() {
    clearTimeout(timer);
    timer = setTimeout(refresh, 60);
  }

  window.addEventListener("resize", later);
  document.addEventListener("click", later); // a dropdown or a hidden cell was opened
  document.addEventListener("toggle", later, true); // <details>
  window.addEventListener("load", () => {
    const typeset = window.MathJax && MathJax.startup && MathJax.startup.promise;
    Promise.resolve(typeset).then(() => document.fonts.ready).then(refresh, refresh);
  });
})();
