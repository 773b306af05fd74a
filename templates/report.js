// Sort a table on its column's data-value (the JSON's number) or its text;
// open every <details> before printing so that paper shows the reasons too
// (not those marked screen-only: long per-robot listings the JSON holds).
(function () {
  function key(td) {
    if (!td) return "";
    var v = td.getAttribute("data-value");
    if (v !== null && v !== "null") return parseFloat(v);
    return td.textContent.trim().toLowerCase();
  }
  document.querySelectorAll("table.sortable").forEach(function (table) {
    var heads = table.querySelectorAll("thead th");
    heads.forEach(function (th, col) {
      th.tabIndex = 0;
      function sort() {
        var up = th.getAttribute("aria-sort") !== "ascending";
        heads.forEach(function (h) { h.removeAttribute("aria-sort"); });
        th.setAttribute("aria-sort", up ? "ascending" : "descending");
        var body = table.tBodies[0];
        var rows = Array.prototype.slice.call(body.rows);
        rows.sort(function (a, b) {
          var x = key(a.cells[col]), y = key(b.cells[col]);
          var c = (typeof x === "number" && typeof y === "number") ? x - y
                  : String(x).localeCompare(String(y));
          return up ? c : -c;
        });
        rows.forEach(function (r) { body.appendChild(r); });
      }
      th.addEventListener("click", sort);
      th.addEventListener("keydown", function (e) { if (e.key === "Enter") sort(); });
    });
  });
  window.addEventListener("beforeprint", function () {
    document.querySelectorAll("details:not(.screen-only)").forEach(function (d) { d.open = true; });
  });
})();
