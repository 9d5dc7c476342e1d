// Sorting of the leaderboard page's tables by a click on a header (pisac_bench/leaderboards/render.py).
document.querySelectorAll("table.sortable").forEach(function (table) {
  table.querySelectorAll("th").forEach(function (th, column) {
    th.addEventListener("click", function () {
      var body = table.tBodies[0];
      var rows = Array.prototype.slice.call(body.rows);
      var ascending = th.getAttribute("data-order") !== "ascending";
      rows.sort(function (a, b) {
        var x = a.cells[column].getAttribute("data-sort"), y = b.cells[column].getAttribute("data-sort");
        var nx = parseFloat(x), ny = parseFloat(y);
        var cmp = (isNaN(nx) || isNaN(ny)) ? String(x).localeCompare(String(y)) : nx - ny;
        return ascending ? cmp : -cmp;
      });
      rows.forEach(function (row) { body.appendChild(row); });
      table.querySelectorAll("th").forEach(function (other) { other.removeAttribute("data-order"); });
      th.setAttribute("data-order", ascending ? "ascending" : "descending");
    });
  });
});
// A link can ask for a sorted table: page.html?sort=cheetah-run&order=descending
(function () {
  var params = new URLSearchParams(window.location.search);
  var column = params.get("sort");
  if (!column) { return; }
  document.querySelectorAll("table.sortable th").forEach(function (th) {
    if (th.textContent === column) {
      th.click();
      if (params.get("order") === "descending") { th.click(); }
    }
  });
})();
